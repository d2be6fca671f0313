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


def glossy_room(light, res=32):
    """A closed box room with diffuse and glossy walls of several roughnesses and a glossy block."""
    mats = {"white": {"diffuse": [0.7, 0.7, 0.7]},
            "red": {"diffuse": [0.6, 0.1, 0.1], "specular": [0.2, 0.2, 0.2], "roughness": 0.6},
            "gloss": {"diffuse": [0.1, 0.2, 0.3], "specular": [0.6, 0.5, 0.4], "roughness": 0.2},
            "mirror": {"diffuse": [0.0, 0.0, 0.0], "specular": [0.9, 0.9, 0.9], "roughness": 0.02,
                       "smith": "separable"}}
    q = lambda o, e1, e2, m: {"type": "quad", "origin": o, "edge1": e1, "edge2": e2, "material": m}
    objects = [q([-1, 0, -1], [0, 0, 2], [2, 0, 0], "gloss"), q([-1, 2, -1], [2, 0, 0], [0, 0, 2], "white"),
               q([-1, 0, -1], [0, 2, 0], [0, 0, 2], "red"), q([1, 0, -1], [0, 0, 2], [0, 2, 0], "white"),
               q([-1, 0, -1], [2, 0, 0], [0, 2, 0], "white"), q([-1, 0, 1], [0, 2, 0], [2, 0, 0], "white"),
               {"type": "box", "min": [-0.4, 0, -0.5], "max": [0.1, 0.7, 0.0], "rotate_y_deg": 25, "material": "mirror"}]
    cam = {"position": [0, 1, 0.95], "look_at": [0, 0.8, 0], "fov_y_deg": 80, "resolution": [res, res]}
    return scene([light], objects, mats, cam)


LIGHTS = {
    "spot": {"type": "spot", "position": [0.2, 1.9, 0.1], "look_at": [0, 0, 0], "intensity": [3, 3, 3],
             "cutoff_deg": 60, "beam_deg": 40},
    "point": {"type": "point", "position": [0.3, 1.5, 0.2], "intensity": [1.0, 0.8, 0.6]},
    "directional": {"type": "directional", "direction": [0.3, -1, 0.2], "irradiance": [2, 2, 2]},
}


def pipeline(d, rsm_resolution=32):
    """(renderer, rsms, vpls, pyramid) for scene dict `d`, run through the library's own stages."""
    import vsgl_cl
    from vsgl_cl import pyramid, raycast

    r = vsgl_cl.Renderer(d, rsm_resolution=rsm_resolution)
    rsms = raycast.render_rsms(r.scene, rsm_resolution, r.tracer)
    vpls = pyramid.upload_vpls(r.runtime, r.scene, rsms)
    pyr = pyramid.build_pyramid(r.runtime, vpls)
    return r, rsms, vpls, pyr



def whole_pixels(scene, tracer, k=16):
    """(H, W) bool: pixels all of whose k x k sub-pixel camera rays (the G-buffer at k times the
    resolution, whose pixel centres are those sub-pixel points) hit the centre's material with
    its shading normal, within a pixel footprint of the centre's tangent plane: pixels wholly on
    one face of their centre's surface, where the reference's footprint average and the G-buffer
    methods' centre value estimate the same. (k = 4 let through pixels down to 0.9 covered.)"""
    import numpy as np
    from vsgl_cl import raycast

    w, h = scene.camera.width, scene.camera.height
    centre = raycast.render_gbuffer(scene, tracer)
    fine = raycast.render_gbuffer(scene.with_resolution(k * w, k * h), tracer)
    mat = fine.material.reshape(h, k, w, k)
    nrm = fine.normal.reshape(h, k, w, k, 3)
    gap = (fine.position.astype(np.float64) + fine.frame_origin).reshape(h, k, w, k, 3) - (
        centre.position.astype(np.float64) + centre.frame_origin)[:, None, :, None, :]
    dist = np.linalg.norm(centre.position.astype(np.float64) + centre.frame_origin - scene.camera.position, axis=-1)
    foot = dist * 2 * np.tan(np.radians(scene.camera.fov_y_deg) / 2) / h       # a pixel's footprint
    n = centre.normal[:, None, :, None, :]
    same = ((mat == centre.material[:, None, :, None]) & (np.sum(nrm * n, axis=-1) > 0.9999)
            & (np.abs(np.sum(gap * n, axis=-1)) <= foot[:, None, :, None]))
    return (centre.material >= 0) & same.all(axis=(1, 3))
