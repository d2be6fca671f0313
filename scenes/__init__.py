"""The shipped scenes (*.json, meshes/*.obj), installed with the package as `vsgl_cl.scenes`:
vsgl_cl.scene.shipped_scenes() (also vsgl_cl.bench.shipped_scenes) lists them, in a wheel as in a checkout."""
