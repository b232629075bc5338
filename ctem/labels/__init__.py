"""Labels for every frame of a trial: :mod:`~ctem.labels.propagation` (full labels from a few annotated key
frames, through 3D), :mod:`~ctem.labels.keyframes` (which frames to annotate), :mod:`~ctem.labels.partial`
(random partial labels in the definitive areas of full ones), :mod:`~ctem.labels.clock` (the camera-mocap clock
offset that propagation's poses need), :mod:`~ctem.labels.poses` (denoised camera poses), and the shared
:mod:`~ctem.labels.edges` (edge pixels of a label map) and :mod:`~ctem.labels.shapes` (random shapes)."""
