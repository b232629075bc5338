"""The reference paper's figures that the studies are compared with: Tables IV and V, Fig. 11 as its text states
it, and its headline recall and mIoU (reference paper, Tables IV and V and section V.A.3; NOTES section 6)."""

from __future__ import annotations

#: Table V: model -> (name in the paper, mIoU %, params M, FLOPs G, FPS on a GTX 1080 at 540x960); paper's order
PAPER_TABLE_V: dict[str, tuple[str, float, float, float, float]] = {
    "esnet": ("ESNet", 90.1, 1.66, 24.12, 41.7),
    "espnetv2": ("ESPNetV2", 92.6, 1.25, 5.64, 61.3),
    "fast-scnn": ("Fast-SCNN", 89.5, 1.14, 1.74, 209.6),
    "lednet": ("LEDNet", 91.4, 0.92, 11.37, 45.2),
    "contextnet": ("ContextNet", 90.7, 0.87, 1.75, 186.6),
    "edanet": ("EDANet", 90.5, 0.68, 8.84, 82.1),
    "cgnet": ("CGNet", 92.8, 0.49, 6.90, 55.4),
    "enet": ("ENet", 90.5, 0.36, 3.94, 67.7),
    "dabnet": ("DABNet", 93.2, 0.75, 10.36, 78.9),
    "dabnet-lite": ("DABNet-Lite", 93.0, 0.39, 6.91, 116.1),
}
#: Table IV: (M, N, batch) -> (mIoU %, params M, FLOPs G, FPS)
PAPER_TABLE_IV: dict[tuple[int, int, int], tuple[float, float, float, float]] = {
    (3, 6, 4): (93.2, 0.75, 10.4, 78.9),
    (2, 4, 4): (92.9, 0.56, 8.3, 103.5),
    (2, 2, 4): (92.7, 0.39, 6.9, 116.1),
    (2, 2, 8): (93.0, 0.39, 6.9, 116.1),
}
#: Fig. 11 as the paper's text states it (no values are printed): share of full labels (%) -> the statement
PAPER_FIG11_TEXT: dict[float, str] = {
    0.0: "above 88",
    10.0: "about +4 points over 0 %",
    20.0: "the rise slows down",
    100.0: "about +1 point over 20 %",
}
#: a sketch of Fig. 11 drawn from that text (for the picture only): 88, +4, slowing, +1
PAPER_FIG11_SKETCH: tuple[tuple[float, ...], tuple[float, ...]] = ((0, 10, 20, 100), (88.0, 92.0, 92.5, 93.5))
#: the paper's headline recall statement (Fig. 8)
PAPER_RECALL = 96.0
PAPER_FULL_MIOU = 93.0
