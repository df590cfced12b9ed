"""A constant-velocity Kalman filter over many tracks at once (bird's-eye view).

State per track: ``x y vx vy`` (metres, metres a second, in the tracking frame); measurement:
the cluster's box centre ``x y``. The filter is a few lines of numpy, batched over every track,
rather than filterpy: filterpy keeps one Python object per track, which costs more per scan than
the whole association here, and a 4-state linear filter needs nothing it adds.
"""

from __future__ import annotations

import numpy as np

#: measurement matrix: position only
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


def transition(dt: float) -> np.ndarray:
    """(4, 4) constant-velocity transition over ``dt`` seconds."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def process_noise(dt: float, accel_std: float) -> np.ndarray:
    """(4, 4) discrete white-noise acceleration (``accel_std`` m/s^2) over ``dt`` seconds."""
    q = np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]]) * accel_std ** 2
    Q = np.zeros((4, 4))
    Q[np.ix_([0, 2], [0, 2])] = q
    Q[np.ix_([1, 3], [1, 3])] = q
    return Q


def predict(X: np.ndarray, P: np.ndarray, dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """X (T, 4), P (T, 4, 4) -> the prediction ``dt`` seconds on."""
    F = transition(dt)
    return X @ F.T, F @ P @ F.T + process_noise(dt, accel_std)


def innovation(X: np.ndarray, P: np.ndarray, Z: np.ndarray, meas_std: np.ndarray | float) -> np.ndarray:
    """Squared Mahalanobis distances (T, M) of measurements Z (M, 2) from the tracks' predicted
    positions; ``meas_std`` (M,) or a scalar, metres."""
    T, M = len(X), len(Z)
    if T == 0 or M == 0:
        return np.zeros((T, M))
    r2 = np.broadcast_to(np.asarray(meas_std, np.float64) ** 2, (M,))
    S = P[:, None, :2, :2] + r2[None, :, None, None] * np.eye(2)        # (T, M, 2, 2)
    d = Z[None, :, :] - X[:, None, :2]                                   # (T, M, 2)
    a, b, c = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * c - b * b
    return (c * d[..., 0] ** 2 - 2 * b * d[..., 0] * d[..., 1] + a * d[..., 1] ** 2) / det


def update(X: np.ndarray, P: np.ndarray, Z: np.ndarray, meas_std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tracks X (T, 4), P (T, 4, 4) updated with their own measurement Z (T, 2)."""
    if not len(X):
        return X, P
    R = (np.asarray(meas_std, np.float64) ** 2)[:, None, None] * np.eye(2)
    S = P[:, :2, :2] + R                                                 # (T, 2, 2)
    K = P[:, :, :2] @ np.linalg.inv(S)                                   # (T, 4, 2)
    y = Z - X[:, :2]
    X = X + np.einsum("tij,tj->ti", K, y)
    P = P - K @ P[:, :2, :]
    return X, P


def gated_pairs(X: np.ndarray, P: np.ndarray, Z: np.ndarray, meas_std: np.ndarray, max_distance: float,
                gate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (track, measurement) pairs within ``max_distance`` metres and within the Mahalanobis
    ``gate`` (squared): (rows, cols, their costs). The cost is the pair's negative log-likelihood up
    to a constant, ``d2 + log det S``: the squared distance alone favours the most uncertain tracks
    (a track born a scan ago, its velocity unknown, takes a car from the track that has followed it
    for seconds). Only the pairs near enough in metres get the Mahalanobis distance, so a scan of 150
    clusters against 400 tracks stays cheap."""
    d = Z[None, :, :] - X[:, None, :2]                                   # (T, M, 2)
    ti, mi = np.nonzero((d[..., 0] ** 2 + d[..., 1] ** 2) <= max_distance ** 2)
    r2 = np.broadcast_to(np.asarray(meas_std, np.float64) ** 2, (len(Z),))[mi]
    a, b, c = P[ti, 0, 0] + r2, P[ti, 0, 1], P[ti, 1, 1] + r2
    dx, dy = d[ti, mi, 0], d[ti, mi, 1]
    det = a * c - b * b
    d2 = (c * dx * dx - 2 * b * dx * dy + a * dy * dy) / det
    ok = d2 <= gate
    return ti[ok], mi[ok], d2[ok] + np.log(det[ok])
