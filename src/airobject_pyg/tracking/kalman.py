"""SORT's Kalman filter on an object's box (Bewley et al., ICIP 2016): constant velocity of its centre and area.

State ``[u, v, s, r, u', v', s']``: the box centre ``(u, v)``, its area ``s`` and aspect ratio ``r = w / h``
(taken as constant), and the velocities of the first three; a measurement is ``[u, v, s, r]``. The matrices and
noise are SORT's (its ``KalmanBoxTracker``): measurement noise ``diag(1, 1, 10, 10)``, initial covariance 10 on
the measured parts and 10,000 on the unobserved velocities, process noise ``diag(1, 1, 1, 1, 0.01, 0.01, 1e-4)``,
and an area that would become negative stops shrinking. The update uses the Joseph form of the covariance.
"""

from __future__ import annotations

import numpy as np

_F = np.eye(7)
_F[0, 4] = _F[1, 5] = _F[2, 6] = 1.0
_H = np.eye(4, 7)
_R = np.diag([1.0, 1.0, 10.0, 10.0])
_P0 = np.diag([10.0, 10.0, 10.0, 10.0, 1e4, 1e4, 1e4])
_Q = np.diag([1.0, 1.0, 1.0, 1.0, 1e-2, 1e-2, 1e-4])


def box_to_measurement(box: tuple[float, float, float, float]) -> np.ndarray:
    """``(x0, y0, x1, y1)`` (exclusive ends) -> ``[u, v, s, r]``."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    if w <= 0 or h <= 0:
        raise ValueError(f"box must have a positive width and height, got {tuple(box)}")
    return np.array([x0 + w / 2, y0 + h / 2, w * h, w / h])


def state_to_box(x: np.ndarray) -> tuple[float, float, float, float]:
    """``[u, v, s, r, ...]`` -> ``(x0, y0, x1, y1)``."""
    u, v, s, r = x[:4]
    w = float(np.sqrt(max(s, 0.0) * max(r, 0.0)))
    h = s / w if w > 0 else 0.0
    return u - w / 2, v - h / 2, u + w / 2, v + h / 2


class BoxKalman:
    """A constant-velocity Kalman filter on one object's box (see the module docstring).

    Args:
        box: The first measured box ``(x0, y0, x1, y1)``, exclusive ends.

    Attributes:
        x: The state ``[7]``.
        P: Its covariance ``[7, 7]``.
    """

    def __init__(self, box: tuple[float, float, float, float]) -> None:
        self.x = np.zeros(7)
        self.x[:4] = box_to_measurement(box)
        self.P = _P0.copy()

    def predict(self) -> tuple[float, float, float, float]:
        """Advance one frame; returns the predicted box."""
        if self.x[2] + self.x[6] <= 0:
            self.x[6] = 0.0
        self.x = _F @ self.x
        self.P = _F @ self.P @ _F.T + _Q
        return self.box

    def update(self, box: tuple[float, float, float, float]) -> None:
        """Correct the state with a measured box."""
        y = box_to_measurement(box) - _H @ self.x
        S = _H @ self.P @ _H.T + _R
        K = np.linalg.solve(S, _H @ self.P).T  # P H^T S^-1 (S and P symmetric)
        self.x = self.x + K @ y
        A = np.eye(7) - K @ _H
        self.P = A @ self.P @ A.T + K @ _R @ K.T

    @property
    def box(self) -> tuple[float, float, float, float]:
        """The current box estimate ``(x0, y0, x1, y1)``."""
        return state_to_box(self.x)
