"""Small analytic scenes for tests, as dicts (SCENE_FORMAT.md)."""


def scene(lights, objects, materials=None, camera=None, **extra):
    d = {
        "format": 1,
        "camera": camera or {"position": [0, 3, 0.001], "look_at": [0, 0, 0], "up": [0, 0, -1],
                             "fov_y_deg": 70, "resolution": [64, 64]},
        "materials": materials or {"white": {"diffuse": [0.8, 0.6, 0.4]}},
        "lights": lights,
        "objects": objects,
    }
    d.update(extra)
    return d


def ground(half=2.0, y=0.0, material="white"):
    return {"type": "quad", "origin": [-half, y, -half], "edge1": [0, 0, 2 * half],
            "edge2": [2 * half, 0, 0], "material": material}


def closed_box(half, material="white"):
    """A box of six quads (inward-facing does not matter: surfaces are two-sided)."""
    return {"type": "box", "min": [-half] * 3, "max": [half] * 3, "material": material}
