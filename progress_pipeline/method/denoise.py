"""Statistical outlier removal, like MATLAB's pcdenoise (defaults: 4 neighbours, threshold 1 standard deviation)."""

from __future__ import annotations

import numpy as np

from .neighbours import Tree


def statistical_outlier_removal(points: np.ndarray, neighbours: int = 4, n_std: float = 1.0) -> np.ndarray:
    """Keep points whose mean distance to their ``neighbours`` nearest neighbours is within mean + n_std * std."""
    if len(points) <= neighbours:
        return points
    distance, _ = Tree(points).query(points, k=neighbours + 1)
    mean_distance = distance[:, 1:].mean(axis=1)  # column 0 is the point itself
    limit = mean_distance.mean() + n_std * mean_distance.std()
    return points[mean_distance <= limit]
