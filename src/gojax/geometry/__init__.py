"""Natural coordinates of a segment (Dumas & Chèze 2007), interpolation and B matrices, segment frames.

The lowest layer: pure functions of arrays, in metres and radians; imports nothing else of gojax.
"""

from ._frames import b_matrix, segment_frame, frame_to_natural, natural_to_frame
from ._natural import split, assemble, point, direction, interpolation_matrix, direction_matrix, geometry, cross, rigid_body_constraints, point_coordinates, direction_coordinates, DISTAL, PROXIMAL

__all__ = ['b_matrix', 'segment_frame', 'frame_to_natural', 'natural_to_frame', 'split', 'assemble', 'point', 'direction', 'interpolation_matrix', 'direction_matrix', 'geometry', 'cross', 'rigid_body_constraints', 'point_coordinates', 'direction_coordinates', 'DISTAL', 'PROXIMAL']
