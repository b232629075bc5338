"""ctem: Common Terrain in Emulated Mars.

Rover recordings (RGB-D, mocap, wheel logs) to a terrain semantic-segmentation dataset, lightweight
segmentation networks trained on it, and dense terrain mechanical properties predicted from them.

Conventions, stated once (see docs/collection-format.md, "Conventions"):

* Poses are 4x4 homogeneous matrices ``T_a_b`` mapping points in frame *b* to frame *a*
  (``p_a = T_a_b @ p_b``). Mocap poses are body-to-world ``T_world_body``; camera poses are
  camera-to-world ``T_world_camera``.
* Quaternions are (x, y, z, w), unit norm, stored sign-continuous along a trajectory.
* Camera frame: x right, y down, z forward (OpenCV). Depth is z-depth (distance along the optical axis),
  stored as uint16 in ``depth_scale`` units per metre (1000 = millimetres); 0 = invalid.
* Pixel centres are at integer coordinates: pixel (u, v) = (column, row) covers [u-0.5, u+0.5).
* World frame of the synthetic yard: z up, the yard spans x in [0, 8] m, y in [0, 6] m.
* Time stamps are float64 seconds; the camera clock reads ``t`` when mocap reads ``t + clock_offset``.
"""

__version__ = "0.1.0"
