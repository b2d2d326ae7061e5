"""Procedural aerial scenes with exact ground truth (depth, normals, classes, ranks, motion).

- `render_scene(seed, ...)`: one static frame of a seeded world.
- `simulate_sequence(seed, n_frames, fps, ...)`: a moving camera over the same world with walking people
  and driving cars, their world trajectories and per-frame boxes, and the exact ground-plane homographies.
- `generate_scene`, `render_view`: the two steps underneath, for custom camera paths.

Class ids and safety ranks: `safeland/labels/maps/sim.json` (also available as label map "sim").

May import: the base modules and `labels`.
"""

from safeland.sim.render import SimFrame, make_camera, render_scene, render_view, rotation_world_from_camera
from safeland.sim.sequence import AgentTrack, Scenario, ground_homography, simulate_sequence
from safeland.sim.world import Scene, class_colors, generate_scene, ranks_from_ids, sim_label_map

__all__ = ["SimFrame", "Scene", "Scenario", "AgentTrack", "render_scene", "render_view", "simulate_sequence",
           "generate_scene", "ground_homography", "make_camera", "rotation_world_from_camera", "ranks_from_ids", "class_colors",
           "sim_label_map"]
