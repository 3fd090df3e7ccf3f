"""The synthetic world: procedural streets with exact depth and pose, in the KITTI layout.

``savo synth`` (and the demo) call :func:`render_world`; the same loaders and evaluators
then serve real and synthetic data. Modules: :mod:`~savo.synth.scene` (street layout as
planar quads), :mod:`~savo.synth.trajectory` (the car's motion),
:mod:`~savo.synth.render` (ray casting), :mod:`~savo.synth.materials` and
:mod:`~savo.synth.textures` (world-anchored, band-limited textures),
:mod:`~savo.synth.writer` (files), :mod:`~savo.synth.world` (putting it together).
"""

from savo.synth.world import (
    SyntheticSequence,
    WorldSummary,
    check_world_args,
    make_sequence,
    render_sequence,
    render_world,
    synth_intrinsics,
)
from savo.synth.writer import SYNTH_VERSION, read_world_json

__all__ = [
    "render_world",
    "render_sequence",
    "make_sequence",
    "synth_intrinsics",
    "check_world_args",
    "read_world_json",
    "SyntheticSequence",
    "WorldSummary",
    "SYNTH_VERSION",
]
