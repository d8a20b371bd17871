"""Numerical tolerances, in one documented place.

All lengths are relative to the scene's bounding-box diagonal (``scale``) or to an element's size,
so a scene in millimetres and one in kilometres take the same decisions.
"""
from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    #: Ray end points are pushed off their surfaces by this fraction of the scene diagonal.
    #: Why: Embree's tnear is fixed at 0 and coordinates are float32 (relative precision 6e-8),
    #: so an offset a few hundred times the float spacing avoids self-hits without visible leaks.
    ray_offset: float = 2e-5
    #: Receiver points are moved this fraction of their element size towards the inside of their
    #: faces. Why: a vertex on a contact edge (a wall's bottom row lies in the floor's plane) must take
    #: the limit from inside its face, as Cycles' bake does; evaluated exactly on the edge the floor
    #: is seen edge-on and the form factor is wrongly 0.
    receiver_inset: float = 1e-3
    #: Ray gathering's rays to the other surfaces (not the emitters' analytic rows, not the
    #: lights' shadow rays) start this fraction of the element size inside the face. Why: in a
    #: concave edge (a ceiling meeting a wall) the light gathered dips like d·log d within the
    #: last millimetre, where half the hemisphere is the other face seen ever closer to its own
    #: edge; a corner valued at the bottom of that dip stands for a dark line that interpolation
    #: spreads over its whole element. 1.5 % (0.5 mm on the Cornell box's 3.5 cm elements) is
    #: where the texels beside a corner see it, and Cycles with them (the oracle averages the
    #: first ~1.5 % of each edge): at 10⁻³ the Cornell box's ceiling corners along the walls
    #: were 2.1 % darker than Cycles', the walls' 0.8–1.2 %; at 1.5 % 0.5–0.6 %. The direct
    #: light has no such dip: it stays at the receiver point.
    gather_inset: float = 0.015
    #: A point is "in front of" a plane when its signed distance exceeds this fraction of the
    #: scene diagonal. Why: coplanar neighbours must exchange nothing (F_ij = 0).
    plane_epsilon: float = 1e-9
    #: Quads whose corners leave their mean plane by more than this fraction of their size are
    #: split into two triangles. Why: radiosity patches must be planar (see split_warped_quads).
    max_quad_warp: float = 1e-5
    #: Face corners closer than this fraction of the scene diagonal are the same point when
    #: looking for coincident faces (a surface modelled twice). Why: duplicates made in Blender
    #: (Shift+D without moving, a mirrored copy) match to float32 precision, ~1e-7 relative.
    coincident_corner: float = 1e-6
    #: Faces whose area is below this fraction of diagonal² are degenerate.
    min_face_area: float = 1e-14
    #: Cross products shorter than this (relative to the edge lengths) contribute nothing to
    #: Lambert's contour sum. Why: the receiver lies on the edge's line, where the limit is 0.
    contour_epsilon: float = 1e-12
    #: Strict mode: fractional slack allowed on invariants (row sums ≤ 1 + eps, non-negativity).
    invariant_slack: float = 1e-6
    #: Strict mode: a shot may land up to this fraction more power than it sent. Why: receivers
    #: are points (element corners) weighted by the element area around them, so the landed power
    #: Σ_r weight_r · F_r→p only approximates A_p · F_p→scene; next to the shooter (a room's
    #: corner) point values overestimate it (measured: up to 1.5 % in a 3 × 3 furnace box, 14 %
    #: on the Cornell box's blocks). Over a whole room it averages out (the closed furnace box
    #: lands exactly what it shoots), which is why rows are not renormalised.
    landed_slack: float = 0.25
    #: Strict mode: a receiver's form factors may sum to this much above 1. Why: the far field
    #: first casts one shadow ray per shooter element and adds rays only where they disagree, so a
    #: partly hidden element that the first ray saw counts as fully visible (measured: up to
    #: 0.9 % over 1 with a cube standing inside a furnace box, 3.7–6.2 % with two
    #: interpenetrating cubes, on a face's inside within the other cube, as the order the rows
    #: are computed in — their random streams — changes); an empty room sums to 1 within 1e-7.
    row_sum_slack: float = 0.1


TOLERANCES = Tolerances()
