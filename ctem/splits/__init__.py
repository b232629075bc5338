"""A CTEM dataset from a collection: frames thinned of near-duplicates, whole trials split into train / val /
test, written in the mmsegmentation folder layout (``ctem build-splits``), and its validation
(``ctem validate``).

Layout::

    DATASET/
      classes.json                               the collection's class map
      img_dir/{train,val,test}/<trial>_<frame>.png   RGB
      ann_dir/{train,val,test}/<trial>_<frame>.png   uint8 index, 255 = ignore (full label, or the partial
                                                     mask for kind=partial)
      ann_full_dir/train/<stem>.png      full label of a train sample that has both a full and a partial one
      ann_partial_dir/train/<stem>.png   its partial mask
      splits.json                        every sample (schema "splits")
      stats.json                         per split images, labelled pixels, class pixels and proportions
      class_proportions.png              bar chart of the class proportions per split
      pack/<split>.h5                    optional HDF5 pack of a split (parameter pack)
"""

from ctem.splits.build import SplitParams, SplitsReport, build_splits
from ctem.splits.validate import validate_dataset

__all__ = ["SplitParams", "SplitsReport", "build_splits", "validate_dataset"]
