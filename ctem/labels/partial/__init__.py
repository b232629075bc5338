"""Random partial labels (``ctem make-partial``): shapes of diverse kinds drawn inside the *definitive areas*
of full label maps, everything else left unlabelled (the class map's ignore index, 255).

Definitive areas: call a pixel an *edge pixel* when one of its 4-neighbours has another value (another
class, or unknown) or when it lies on the frame's outermost rows or columns. A labelled pixel is definitive
when no edge pixel is closer than ``margin`` (Euclidean, pixel centres): the ``margin`` pixels of every
region nearest to its edge are stripped, at class boundaries, unknown pixels and the frame border alike
(with ``margin`` 8 the outermost 8 rows and columns stay unlabelled). A definitive pixel is therefore more
than ``margin`` px from any pixel of another class or unknown, and a pixel ``margin + 1`` px or more from
all of them (and from outside the frame) is always definitive: the per-class erosion by a distance
transform, to within one pixel, computed once for all classes (a disc erosion up to margin 12, the exact
distance transform beyond). For propagated labels, pixels of confidence below the threshold count as
unknown, so the margin keeps shapes away from them too.

Small regions: a region (the 4-connected non-edge pixels of one class) whose inradius r, its largest distance
from its edge, is under ``2 * margin`` gets the margin ``max(min_margin, floor(r / 2))`` instead: a rock a few
metres off, too small for 8 px, keeps its core rather than vanishing. On the CTEM-sized set's 5 partially
labelled trials (1,200 frames, 1,033 of them show rock; ``--per-class``), the fixed margin's masks keep 6.5 %
of the rocks' pixels against 20-24 % of the terrain classes' and no rock at all in 178 of those frames;
``min_margin`` 3 keeps 9.8 % and loses rock in 36. ``min_margin >= margin`` is the fixed margin.

Per frame, a target coverage (fraction of the frame's pixels) is drawn uniformly from ``coverage``; shapes
are placed at random definitive pixels (the shape's anchor on the seed), clipped to the definitive area of
the seed's class and to still-unlabelled pixels, until the target is reached. Requested shape areas are
log-uniform between 0.05 % of the frame and the frame's target coverage (at most 15 % of the frame),
so shapes range from small to large. Coverage never exceeds the upper bound (the last shape is trimmed to the
pixels nearest its seed); it reaches the lower bound unless the definitive area is too small: the target
is capped at 80 % of the definitive area so that partial labels stay shapes, not an eroded full label.
With ``per_class`` each class present in the definitive areas first gets one shape of its own.

Random numbers: each frame has its own generator, derived from (seed, trial id, frame index), so the
output of a frame does not depend on which other frames or trials are processed, nor in which order.

Where each part lives: :mod:`~ctem.labels.partial.params` (the parameters), :mod:`.definitive` (definitive
areas), :mod:`.mask` (one frame's partial label, its random generator), :mod:`.run` (a collection: checks,
outputs, statistics, reports), :mod:`.figure` (the picture of the paper's Fig. 7).
"""

from ctem.labels.partial.definitive import definitive_areas, largest_margin
from ctem.labels.partial.figure import draw_partial_figure, partial_figure_from_collection, pick_figure_frames
from ctem.labels.partial.mask import frame_rng, make_partial_mask
from ctem.labels.partial.params import PartialParams
from ctem.labels.partial.run import (
    PartialReport,
    TrialPartialReport,
    make_partial_collection,
    read_report,
    shape_statistics,
)

__all__ = [
    "PartialParams", "PartialReport", "TrialPartialReport", "definitive_areas", "draw_partial_figure", "frame_rng",
    "largest_margin", "make_partial_collection", "make_partial_mask", "partial_figure_from_collection",
    "pick_figure_frames", "read_report", "shape_statistics",
]
