"""Shared fixtures: a minimal valid scene (camera, one material, one light, one quad)."""
import copy
import json

import pytest

MINIMAL_SCENE = {
    "format": 1,
    "name": "tiny",
    "camera": {"position": [0, 1, 3], "look_at": [0, 0, 0], "fov_y_deg": 40, "resolution": [16, 16]},
    "materials": {"white": {"diffuse": [0.5, 0.5, 0.5]}},
    "lights": [{"type": "spot", "position": [0, 2, 0], "look_at": [0, 0, 0],
                "intensity": [5, 5, 5], "cutoff_deg": 60}],
    "objects": [{"type": "quad", "origin": [-1, 0, -1], "edge1": [0, 0, 2], "edge2": [2, 0, 0],
                 "material": "white"}],
}


@pytest.fixture
def minimal_scene():
    """A fresh deep copy of MINIMAL_SCENE (mutate freely)."""
    return copy.deepcopy(MINIMAL_SCENE)


@pytest.fixture
def scene_file(tmp_path, minimal_scene):
    """MINIMAL_SCENE written to tmp_path/scene/tiny.json (16x16 pixels)."""
    d = tmp_path / "scene"
    d.mkdir()
    p = d / "tiny.json"
    p.write_text(json.dumps(minimal_scene))
    return p
