"""Controls of a trajectory: a planar double integrator from a fixed initial state.

CIOC takes its gradients and Hessians with respect to controls, not positions (with every position
free the Hessian is singular: speed, acceleration and jerk do not change under translation). The
model is p_(t+1) = p_t + v_t dt, v_(t+1) = v_t + u_t dt with u_t the Cartesian acceleration, i.e.
(a_lon, a_lat) turned by the heading. Why not (acceleration, curvature): interactive egos stand still,
where curvature (and heading) are undefined and the model's Jacobian loses rank; the double integrator
is linear, so J = dp/du is one constant lower-triangular matrix and there is no second-order
dynamics term in the Hessian.

The initial state (p_0, v_0) is fixed; the N - 2 controls u_0 .. u_(N-3) set p_2 .. p_(N-1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from roundabout_env.kinematics import DT, smooth


@dataclass(frozen=True, eq=False)
class ControlTrajectory:
    """A trajectory as initial state and controls (float64 tensors), with the positions they came from."""

    p0: torch.Tensor        # (2,)
    v0: torch.Tensor        # (2,)
    u: torch.Tensor         # (N-2, 2)
    xy: np.ndarray          # (N, 2) the (smoothed) positions the controls reproduce

    @property
    def n(self) -> int:
        return self.u.shape[0] + 2

    @property
    def dim(self) -> int:
        return int(self.u.numel())


def rollout(u: torch.Tensor, p0: torch.Tensor, v0: torch.Tensor) -> torch.Tensor:
    """Positions (..., N, 2) of controls (..., N-2, 2) from (p0, v0) (broadcast); differentiable, batched."""
    vel = v0.unsqueeze(-2) + DT * torch.cumsum(u, dim=-2)           # v_1 .. v_(N-2)
    vel = torch.cat([v0.expand(*u.shape[:-2], 1, 2), vel], dim=-2)   # v_0 .. v_(N-2)
    steps = torch.cumsum(vel * DT, dim=-2)
    return torch.cat([p0.expand(*u.shape[:-2], 1, 2), p0.unsqueeze(-2) + steps], dim=-2)


def inverse_dynamics(xy: np.ndarray, smoothed: bool = True) -> ControlTrajectory:
    """The controls that reproduce a position series: second differences of its Savitzky-Golay smoothed
    positions (the project's one smoother; raw 10 Hz positions would put rounding noise in the controls)."""
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        raise ValueError(f"positions must have shape (N, 2) with N >= 3, got {xy.shape}")
    if not np.isfinite(xy).all():
        raise ValueError("positions contain non-finite values")
    p = smooth(xy)[0] if smoothed else xy
    u = (p[2:] - 2 * p[1:-1] + p[:-2]) / DT ** 2
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64)  # noqa: E731
    return ControlTrajectory(t(p[0]), t((p[1] - p[0]) / DT), t(u), p)


def rollout_error(ct: ControlTrajectory) -> float:
    """Largest distance (m) between the rollout of the controls and the positions they were taken from."""
    with torch.no_grad():
        back = rollout(ct.u, ct.p0, ct.v0).numpy()
    return float(np.hypot(*(back - ct.xy).T).max())
