"""Natural coordinates of a segment (Dumas & Chèze 2007), interpolation and B matrices, segment frames.

The lowest layer: pure functions of arrays, in metres and radians; imports nothing else of gojax.
"""

from ._frames import b_matrix, frame_to_natural, natural_to_frame, segment_frame
from ._natural import (
    DISTAL,
    PROXIMAL,
    assemble,
    cross,
    direction,
    direction_coordinates,
    direction_matrix,
    geometry,
    interpolation_matrix,
    inverse3,
    point,
    point_coordinates,
    rigid_body_constraints,
    solve3,
    split,
)

__all__ = [
    "b_matrix",
    "segment_frame",
    "frame_to_natural",
    "natural_to_frame",
    "split",
    "assemble",
    "point",
    "direction",
    "interpolation_matrix",
    "direction_matrix",
    "geometry",
    "cross",
    "rigid_body_constraints",
    "point_coordinates",
    "direction_coordinates",
    "inverse3",
    "solve3",
    "DISTAL",
    "PROXIMAL",
]
