"""The emulated-Mars yard: terrain heightfield, terrain patches, rocks, the hall around it, and rendering.

World frame: z up; the yard spans x in [0, 8] m, y in [0, 6] m; the hall floor lies at ``FLOOR_Z``.

Each trial re-arranges the yard (patches, rocks) and its light, as the paper's trials do; the materials stay
the same yard's (a trial only moistens the sand by a percent or two). Every class shows in every trial: one
patch of each terrain type (one group of four per ~6 m^2 of ground in view) is anchored on the ground the camera
sees, and a few rocks too (:class:`Yard`'s ``view_points``). Appearance comes from per-class procedural
materials whose features a 135x240 image still resolves at a few metres: smooth sand with wind ripples 8-15 cm
apart (soil); the same sand with stones of 2-6 cm over a fifth of it (stony soil); packed stones of 1-4 cm over
a dark bed (gravel); dark slabs 20-60 cm across, tilted and tinted each, with strata and cracks (bedrock);
boulders of the bedrock's stone (rock); a hall of grey concrete, walls of their own finish each (one of the
sand's beige) and equipment (background). Colours overlap where the materials do (the stony soil's sand is the
soil's, the rocks' stone the bedrock's, the floor's greys the gravel's), and each trial has its own light, so
that colour alone does not label a trial: texture and context do (``docs/results.md`` gives the mIoU of a
per-pixel colour classifier, :mod:`ctem.seg.colour_baseline`, on the CTEM-sized set's test trials). Lambertian
shading with cast shadows and a per-trial light (direction; brightness within +-40 % and white balance within
+-12 %, as the hall's lamps and the camera's automatic exposure give on other days; ambient). Rendering casts
one ray per pixel centre with Open3D's ``RaycastingScene`` (CPU).

The driving wheels never meet a rock (rocks keep clear of the path) nor background (the path keeps inside the
yard, :mod:`ctem.synth.path`): they drive on soil, stony soil, gravel and bedrock, and bedrock, drivable in the
class map, gives them its own properties (stiff: N about 0.1).
"""

from __future__ import annotations

import numpy as np

from ctem.io.classes import ClassMap
from ctem.synth.hall import FLOOR_Z, Hall
from ctem.synth.materials import Materials
from ctem.synth.render import Rendering
from ctem.synth.rocks import Rocks
from ctem.synth.terrain import BACKGROUND_NAME, ROCK_NAME, TERRAIN_NAMES, TEXEL, YARD_X, YARD_Y, Terrain


class Yard(Terrain, Materials, Rocks, Hall, Rendering):
    """One arrangement of the yard, drawn from ``rng``.

    ``avoid`` is an (n, 2) polyline (the rover's path) that rocks keep clear of, and ``view_points`` (n, 2)
    points of the ground the camera sees, nearest first (:func:`ctem.synth.generate.view_footprint`): the anchor
    patches, one of each terrain type per group of four, sit at k-means centres of them, ``ROCKS_IN_VIEW`` rocks
    of 25-50 cm on the nearer half of them and most others near them, so that every class shows and rocks
    occlude.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        classes: ClassMap,
        avoid: np.ndarray | None = None,
        view_points: np.ndarray | None = None,
    ) -> None:
        self.rng = rng
        self.class_ids = np.array([classes.id_of(n) for n in TERRAIN_NAMES], np.uint8)
        self.rock_id = np.uint8(classes.id_of(ROCK_NAME))
        self.background_id = np.uint8(classes.id_of(BACKGROUND_NAME))
        self.tw, self.th = int(round(YARD_X / TEXEL)), int(round(YARD_Y / TEXEL))
        self._make_patches(view_points)
        self._make_heights()
        # textures are the costly part and only rendering needs them: made on first use, from their own
        # random stream, so that the yard is the same whether or not (and when) they are made
        self._texture_seed = int(rng.integers(2**63))
        self._albedo: np.ndarray | None = None
        self._make_rocks(avoid, view_points)
        self._make_hall()
        self._make_light()
        self._build_scenes()


__all__ = ["FLOOR_Z", "YARD_X", "YARD_Y", "Yard"]
