"""Evaluation of a capture: silhouette disagreement (PDE, IoU), joint errors against ground truth,
plots, overlay images and videos, and the HTML report written by ``skintrack eval``."""
