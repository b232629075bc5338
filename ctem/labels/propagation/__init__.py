"""Label propagation (``ctem propagate-labels``): full label maps for every frame of a trial from a few
annotated key frames, through 3D.

The method. Every pixel of a target frame with valid depth is back-projected with the target's depth, moved
into each of the nearest key frames (up to ``max_keys`` within ``window`` frames, the nearest before and the
nearest after first) and projected there to the nearest key pixel (inverse warping). The key accepts it only
when its own depth there agrees with the predicted depth within ``depth_tol`` of that depth: a surface hidden
in the key (behind a rock, say) gets no label from that key instead of the occluder's. Each accepting key
votes with weight ``q = w_time * w_depth * w_hole * w_edge``: less for a farther key (``1 - TIME_DECAY * d``,
never below ``TIME_WEIGHT_FLOOR``), for a depth residual in the second or last third of the tolerance
(``DEPTH_DECAY``), where the key's depth was interpolated across a small hole (``HOLE_FACTOR``) and where the
key pixel lies on an edge of its annotation (``EDGE_FACTOR``). Fusion: a vote counts ``q`` times the key's
priority ``1 / (1 + d / PRIORITY_SCALE)`` (the nearer key prevails where keys disagree); the class of largest
summed vote wins, with confidence ``agreement * max(q)``; a winner ahead by less than ``CONTEST_MARGIN`` of
all votes leaves the pixel unknown (255, confidence 0). Confidence is stored in steps of
``1 / CONFIDENCE_LEVELS``. Key frames keep their annotation byte for byte.

Real sensors (the defaults since issue 16). Each geometric correspondence is corrected by the images
(``residual_align``, :mod:`.residual`): DIS optical flow from the target to the key, initialised with the
geometric correspondence, moves it where the move is small, matches the target better and stays on the key
surface it started on; the depth test is then made at the corrected key pixel, after the warp's smooth depth
bias (a pose or calibration error's, estimated per cell from the frame's own measured residuals and clipped to
one tolerance: :mod:`.bias`) is taken out of the predicted depths. Mixed ("flying") pixels
between two surfaces get no label and a key's are not used (``reject_mixed``).

Labels where depth is missing (issue 28, ``docs/propagation.md``). Before anything else each key's relative pose
is corrected by the images where they disagree with it (``pose_refine``, :func:`.residual.refine_pose`: a RANSAC
fit to a coarse geometry-initialised flow, kept only where more points and the images agree with it). Pixels
without depth (``fill="flow"``) take the depth of the key's measured points that land on them (a depth
completion from the key's geometry, :func:`.splat.splat_depth`), the rest a depth filled from the target's own
valid depth; they are warped and corrected as the others, depth-tested (``HOLE_TOL_FACTOR`` tolerances) where the
key measured depth at their correspondence, and vote at lower weight. ``fill="splat"`` instead moves labelled key
points forward into the target, the nearest per pixel (a z-buffer) giving its label; ``fill="none"`` leaves them
255. The confidence says how a label was obtained: 0.5-1 depth-tested (the pixel has depth), 0.05-0.45 filled.
Coverage in ``propagation.json`` is of the whole frame (``coverage``) and of the valid-depth pixels
(``coverage_valid_depth``). Poses are the mocap at
the frame stamps plus the clock offset (the recording's, a number, or ``"auto"``: estimated), denoised over
+-``pose_smoothing`` seconds, by default a half-window chosen from the pose stream (:mod:`ctem.labels.poses`).

Where each part lives: :mod:`~ctem.labels.propagation.params` (the parameters), :mod:`.keys` (which keys,
a key prepared for lookups), :mod:`.warp` (one key's votes: projection, depth test, weights), :mod:`.fuse`
(several keys' votes combined, confidence), :mod:`.residual` (correspondences corrected by the images, mixed
pixels, depth holes filled), :mod:`.bias` (the warp's smooth depth bias), :mod:`.splat` (filling pixels without
depth by splatting), :mod:`.frame` (one target frame), :mod:`.run` (a collection: checks, poses, workers,
outputs, reports), :mod:`.overlay` (a picture of the result).
"""

from ctem.labels.propagation.frame import FrameResult, propagate_frame
from ctem.labels.propagation.fuse import CONFIDENCE_LEVELS, CONTEST_MARGIN, confidence_bytes, fuse_votes, key_priority
from ctem.labels.propagation.keys import KeyFrame, fill_holes, select_keys
from ctem.labels.propagation.overlay import save_propagation_overlay
from ctem.labels.propagation.params import FILLS, PropagationParams
from ctem.labels.propagation.run import (
    PropagationReport,
    TrialPropagationReport,
    propagate_collection,
    read_report,
    resolve_time_offset,
    trial_poses,
)
from ctem.labels.propagation.splat import SPLAT_FACTOR, splat_keys
from ctem.labels.propagation.warp import project_to_key, residual_step, time_weight, visibility, warp_votes

__all__ = [
    "CONFIDENCE_LEVELS", "CONTEST_MARGIN", "FILLS", "SPLAT_FACTOR", "FrameResult", "KeyFrame", "PropagationParams",
    "PropagationReport", "TrialPropagationReport", "confidence_bytes", "fill_holes", "fuse_votes", "key_priority",
    "project_to_key", "propagate_collection", "propagate_frame", "read_report", "residual_step",
    "resolve_time_offset", "save_propagation_overlay", "select_keys", "splat_keys", "time_weight", "trial_poses",
    "visibility", "warp_votes",
]
