"""``ctem map``: the terrain map a rover plans on. Every frame of a trial fused into a top-down grid in the world
frame: per cell the class distribution (confidence-weighted votes), the height and its spread, the number of
observations and, with a ``properties.json``, the N and phi mixture's mean and std (the paper's eq. 7-9 per cell).

Conventions: the map frame is the world frame rotated so that up is +z (:mod:`ctem.mapping.ground`: world z on
the yard, else the poses' gravity direction or a plane fit; the choice and why are written into the map); the
grid lies on its xy plane, cell (r, c) covering x in [x0 + c cell, x0 + (c + 1) cell), y in [y0 + r cell,
y0 + (r + 1) cell) (rows go with +y: draw with ``origin="lower"``); heights are map z in metres. Frames are read
one at a time (:mod:`ctem.mapping.fuse`): memory is set by the grid (about (K + 4) x 8 bytes per cell of the
area within ``max_range`` of the path), not by the trial's length; the map written is cropped to the observed
cells.

``OUT/<trial>/`` holds:

* ``map.h5``: root attributes (schema ``map``: format, trial, frame, cell, origin, shape, T_map_world, ground,
  ground_up, ground_note, source, classes, class_ids, class_colors, ignore_index, properties, max_range,
  frames_used, definitions) and the (rows, cols) datasets ``class`` (uint8 class id, ignore index where no pixel
  voted), ``class_probability`` (rows, cols, K) float32, ``vote_weight``, ``entropy`` (class entropy / ln K),
  ``height_mean``, ``height_std`` (m, NaN unobserved), ``points`` (pixels), ``frames`` (observations: frames that
  saw the cell), with properties ``N_mean``, ``N_std``, ``phi_mean``, ``phi_std`` (deg), and ``route`` (n, 3) the
  body origin of every frame fused (map frame), ``route_frames`` (n,) their indices;
* ``map.json``: the summary (schema ``map_report``);
* ``classes.png``, ``height.png``, ``N.png``, ``phi.png`` (with properties), ``uncertainty.png``,
  ``observations.png``: pictures with the driven route on top;
* ``terrain.ply``: the labelled cells as a coloured point cloud (cell centre, mean height, class colour;
  binary PLY that Open3D, CloudCompare and MeshLab open).

Where each part lives: :mod:`.params`, :mod:`.ground`, :mod:`.sources` (labels, ground truth, predictions),
:mod:`.fuse` (the streaming fuser), :mod:`.write` (map.h5, PLY), :mod:`.pictures`, :mod:`.run` (:func:`run_map`).
"""

from ctem.mapping.fuse import Fuser, GridSpec
from ctem.mapping.ground import Ground, choose_ground
from ctem.mapping.params import MAX_CELLS, MapParams
from ctem.mapping.run import REPORT_FILE, MapReport, TrialMapReport, run_map
from ctem.mapping.write import MAP_FILE, PLY_FILE, read_map

__all__ = ["MAP_FILE", "MAX_CELLS", "PLY_FILE", "REPORT_FILE", "Fuser", "GridSpec", "Ground", "MapParams",
           "MapReport", "TrialMapReport", "choose_ground", "read_map", "run_map"]
