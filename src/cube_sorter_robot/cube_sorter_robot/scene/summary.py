"""A human-readable summary of a scene and the rough reach test it uses. No ROS."""

from __future__ import annotations

import math
from collections import Counter

from .model import NOMINAL_REACH_M, NOMINAL_TALL_REACH_M, TALL_LAYER, CubeSpec, Scene


def cube_nominally_reachable(scene: Scene, cube: CubeSpec) -> bool:
    """Rough reach test from spec.md's numbers (not IK): the centre's radius lies within
    ``NOMINAL_REACH_M``, and within ``NOMINAL_TALL_REACH_M`` from layer ``TALL_LAYER`` up."""
    radius = math.hypot(cube.x_m, cube.y_m)
    upper = NOMINAL_TALL_REACH_M if cube.layer >= TALL_LAYER else NOMINAL_REACH_M[1]
    return NOMINAL_REACH_M[0] <= radius <= upper


def describe_scene(scene: Scene) -> str:
    """A few human-readable lines about the scene (counts, ids, layers, boxes, camera)."""
    ids = Counter(c.marker_id for c in scene.cubes)
    layers = Counter(c.layer for c in scene.cubes)
    far = [c.name for c in scene.cubes if not cube_nominally_reachable(scene, c)]
    lines = [f"scene {scene.name!r}: {scene.dictionary}, cube {scene.cube_size_m * 1000:.0f} mm "
             f"(marker {scene.cube_marker_size_m * 1000:.0f} mm, "
             f"{scene.cube_mass_kg * 1000:.0f} g)"]
    if scene.cubes:
        id_text = ", ".join(f"id {k}: {v}" for k, v in sorted(ids.items()))
        layer_text = ", ".join(f"{layers[k]}" for k in range(max(layers) + 1))
        lines.append(f"  cubes: {len(scene.cubes)} ({id_text}); per layer from 0: {layer_text}")
    else:
        lines.append("  cubes: none")
    lines.append(f"  boxes: {len(scene.boxes)} (ids "
                 f"{', '.join(str(b.marker_id) for b in scene.boxes) or '-'}) of box_marker_ids "
                 f"{list(scene.box_marker_ids)}")
    lines.append(f"  outside nominal reach ({NOMINAL_REACH_M[0]}..{NOMINAL_REACH_M[1]} m, "
                 f"{NOMINAL_TALL_REACH_M} m from layer {TALL_LAYER}): "
                 + (", ".join(far) if far else "none"))
    cam = scene.camera
    lines.append(f"  camera at {list(cam.position_m)} looking at {list(cam.look_at_m)}, "
                 f"{cam.width_px}x{cam.height_px} px, fovy {cam.fovy_deg} deg")
    return "\n".join(lines)
