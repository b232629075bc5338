"""Estimate the camera-mocap clock offset from depth consistency between nearby frames.

A wrong clock offset moves every camera pose along the trajectory; frames then disagree about the scene.
For a candidate offset ``d`` (mocap time = camera time + d), every frame's pose is
``T_world_body(t + d) @ T_body_camera``. Points of frame *i* (back-projected from its depth) are moved
into frame *j* with those poses and compared with frame *j*'s own depth (bilinear, only where all four
neighbours are valid). The consistency of a candidate is::

    C(d) = mean over all sampled points of  1 - r^2 / (r^2 + tau^2),   r = (z_moved - z_j) / z_j

(a Geman-McClure score in [0, 1]). Only points that land on valid depth at every coarse offset are
scored (a fixed support), so that an offset is not preferred merely for keeping more points in view. The
estimate maximises C over ``[centre - search, centre + search]``, where the centre is the recording's
stored offset: a coarse grid (``search / 20`` steps), then a fine grid (a tenth of that) around the coarse
peak with ``tau`` re-estimated from the residuals there (1.4826 x median absolute residual, within
[0.002, 0.05]), then a parabola through the best fine point and its neighbours.

Only changes of velocity make the offset observable (a uniform motion moves every frame by the same
amount), so pairs of frames up to ``max_dt`` apart are used in both directions, and a trial needs some
changes of motion (turns, bumps) over its length. On synthetic yards (tools/bench_clock_offset.py) 48
frames (9.6 s) gave errors within 5 ms in 7 of 8 trials; the eighth drives a steady arc, which leaves the
offset unobservable even with exact poses, and its standard error (22 ms) says so. 12 frames (2.4 s)
gave errors within 5 ms in about half the trials. The mocap is smoothed first (cubic smoothing
splines on overlapping chunks, penalties by cross-validation, :func:`smooth_mocap`): its sample noise
otherwise ripples C at the mocap period and biases the peak by several milliseconds.

Confidence: a delete-a-group jackknife over up to 20 contiguous blocks of frames gives the standard error
of the offset (it cannot see errors common to all frames, such as the mocap noise left after smoothing);
the report also gives C at the estimate, at the stored offset and at zero, and says when the peak lies on
the edge of the search window (the true offset may then lie outside it).

Where each part lives: :mod:`~ctem.labels.clock.params` (the parameters), :mod:`.smoothing` (the mocap
smoothing splines), :mod:`.estimate` (the consistency score and the offset search), :mod:`.run` (trials of a
collection, storing the offset, the report and its picture).
"""

from ctem.labels.clock.estimate import ClockOffsetEstimate, describe, estimate_clock_offset
from ctem.labels.clock.params import ClockOffsetParams
from ctem.labels.clock.run import (
    ClockOffsetReport,
    TrialClockOffset,
    estimate_clock_offsets,
    estimate_trial_clock_offset,
    plot_estimate,
    store_clock_offset,
)
from ctem.labels.clock.smoothing import smooth_mocap, spline_fit

__all__ = ["ClockOffsetEstimate", "ClockOffsetParams", "ClockOffsetReport", "TrialClockOffset", "describe",
           "estimate_clock_offset", "estimate_clock_offsets", "estimate_trial_clock_offset", "plot_estimate",
           "smooth_mocap", "spline_fit", "store_clock_offset"]
