from setuptools import setup

setup(
    name="vsgl-cl",
    version="0.1.0",
    description="Virtual Spherical Gaussian Lights (Tokuyoshi 2015) for glossy indirect light on OpenCL",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    license="MIT",
    python_requires=">=3.10",
    packages=["vsgl_cl", "vsgl_cl.cl_kernels", "vsgl_cl.scenes"],
    package_dir={"vsgl_cl": "vsgl_cl", "vsgl_cl.cl_kernels": "cl_kernels", "vsgl_cl.scenes": "scenes"},
    package_data={"vsgl_cl.cl_kernels": ["*.cl", "*.h"], "vsgl_cl.scenes": ["*.json", "meshes/*.obj"]},
    install_requires=["numpy>=1.24", "pyopencl>=2024.1", "pocl-binary-distribution>=3.0",
                      "embreex>=4.3", "OpenEXR>=3.3", "Pillow>=10", "tqdm>=4.60",
                      "flip-evaluator>=1.7"],
    extras_require={"test": ["pytest>=8", "scipy>=1.11", "hypothesis>=6.100", "matplotlib>=3.7"],
                    "bench": ["matplotlib>=3.7"]},
    entry_points={"console_scripts": ["vsgl-cl=vsgl_cl.cli:main"]},
)
