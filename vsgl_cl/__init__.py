"""vsgl-cl: Virtual Spherical Gaussian Lights (Tokuyoshi 2015) on any OpenCL device.

    import vsgl_cl
    scene = vsgl_cl.load_scene("scenes/cornell_glossy.json")
    frame = vsgl_cl.Renderer(scene).render(method="direct")
    frame.save("out.exr")
"""
from .device import DeviceError, devices
from .frame import Frame
from .renderer import Renderer, render
from .generate import Lobe, VSGLSet
from .scene import Scene, SceneError, load_scene

__version__ = "0.1.0"
__all__ = ["load_scene", "Scene", "SceneError", "Renderer", "render", "Frame", "devices", "VSGLSet", "Lobe",
           "DeviceError", "__version__"]
