"""Estimate the camera-to-body extrinsic ``T_body_camera`` and the clock offset from the recording itself.

A wrong ``T_body_camera`` moves every camera pose by a pose-dependent amount (``T_world_camera =
T_world_body(t + offset) @ T_body_camera``), so nearby frames disagree about the scene just as they do for a
wrong clock offset. For a candidate correction ``x`` (three rotation angles about the body axes, deg; the
camera's position change in the body frame, mm; one clock-offset change per trial, ms; the depth stream's
registration error, two angles about the colour camera's x and y, deg) sampled depth pixels of frame *i* are moved
into frame *j* of every pair up to ``max_dt`` apart and compared with frame *j*:

* depth term: ``r = (z_moved - D_j(u, v)) / z_moved``, D_j bilinear on a lightly blurred depth map, only where
  all four neighbours are valid; holes and occluding-edge (mixed) pixels (3x3 range above 5 % of the depth)
  are dropped from both the samples and the maps;
* photometric term (``photometric`` > 0): bright-edged pixels with depth, ``r = G_j(u, v) - G_i``, grey levels of
  blurred images (the colour camera's own timing and mount: the depth stream of a realistic sensor is exposed a
  few ms later and registered with an error, the colour is not). With ``registration`` (the default, where the
  photometric term is on) the depth term's points move with the registration ``Q`` (``Q^-1 T_rel Q``), so that
  the depth's misregistration is estimated beside the extrinsic instead of biasing it; it is reported, not
  stored (no later stage reads it).

Both are scaled by their robust scale (1.4826 x median |r|) and weighed by Cauchy's loss ``0.5 log(1 + s^2)``;
a point that leaves the view or lands on a hole costs the loss of 10 scales (a fixed support per step, so that
no candidate wins by losing points). The solve (:mod:`.solve`): a coarse grid over the offset (41 steps over
``+- search_s``), then Levenberg-Marquardt on the IRLS normal equations (central-difference Jacobian), in two
rounds (scales at the start, then at the first estimate), with a weak pull to the prior. Several trials of one
rig are pooled: one extrinsic, one registration, one offset per trial.

Confidence (:mod:`.observe`): a linearised delete-a-block jackknife (``jackknife`` blocks of frames per trial)
gives the standard errors; the data Hessian's eigen-decomposition in goal units (1 mm, 0.05 deg, 2 ms), scaled
by the jackknife, gives each direction's standard error. A direction beyond ``weak`` goals is unobservable, and so
is a parameter whose own standard error exceeds ``weak`` goals: it is said in words (a rover on flat ground
rotates only about its vertical: the camera's height along it is not observable; a steady arc makes an offset
look like a turn of the mount), keeps the prior, and is never stored.

Where each part lives: :mod:`.params`, :mod:`.problem` (the evidence and the residuals), :mod:`.solve`,
:mod:`.observe`, :mod:`.run` (trials of a collection, the report, the picture, storing).
"""

from ctem.labels.calibrate.observe import Observability, observe
from ctem.labels.calibrate.params import CalibrateParams
from ctem.labels.calibrate.problem import TrialProblem, correction, extrinsic
from ctem.labels.calibrate.run import (
    CalibrateReport,
    TrialCalibration,
    calibrate_trials,
    fingerprint,
    plot_calibration,
    run_calibrate,
    store_calibration,
)
from ctem.labels.calibrate.solve import Solution, solve

__all__ = ["CalibrateParams", "CalibrateReport", "Observability", "Solution", "TrialCalibration", "TrialProblem",
           "calibrate_trials", "correction", "extrinsic", "fingerprint", "observe", "plot_calibration",
           "run_calibrate", "solve", "store_calibration"]
