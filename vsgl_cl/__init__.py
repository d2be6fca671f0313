"""vsgl-cl: Virtual Spherical Gaussian Lights (Tokuyoshi 2015) on any OpenCL device.

    import vsgl_cl
    scene = vsgl_cl.load_scene("scenes/cornell_glossy.json")
    frame = vsgl_cl.Renderer(scene).render(method="vsgl")
    frame.save("out.exr")
"""
from .device import DeviceError, devices
from .frame import Frame
from .renderer import Renderer, render
from .generate import Lobe, VSGLSet
from .scene import Scene, SceneError, SceneWarning, load_scene
from . import sgmath   # vsgl_cl.sgmath: the device's own shading math on numpy arrays

__version__ = "0.1.0"
__all__ = ["load_scene", "Scene", "SceneError", "SceneWarning", "Renderer", "render", "Frame", "devices", "VSGLSet", "Lobe",
           "DeviceError", "sgmath", "__version__"]
