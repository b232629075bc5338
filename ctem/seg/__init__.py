"""Semantic segmentation: models, losses, augmentation, training, metrics and profiling."""
