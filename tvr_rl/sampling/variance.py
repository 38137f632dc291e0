"""Temporal variance ``V(t)``: how far a sampled action may turn away from the demo action (Sec. III-A).

The paper controls the cosine similarity between a sampled action and the demo action with a
temporal variance that is small at the start of a task (``p = 0``), large in the middle (free motion)
and small again at the end (the goal is nearly deterministic), and picks a quadratic kernel. Here the
variance is an angle: :class:`TemporalVariance` maps the task time ``tau in [0, 1]`` to a cone
half-angle ``theta(tau) in [theta_min, theta_max]`` through a weight ``w(tau) in [0, 1]``::

    theta(tau) = theta_min + (theta_max - theta_min) * w(tau)

Examples:
    >>> import math
    >>> from tvr_rl.sampling import TemporalVariance
    >>> v = TemporalVariance()  # quadratic, theta in [pi/12, pi/4] as in Sec. IV
    >>> round(v(0.0), 4) == round(math.pi / 12, 4), round(v(0.5), 4) == round(math.pi / 4, 4)
    (True, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch

KERNELS = ("quadratic", "constant", "gaussian", "piecewise")

TauLike = float | torch.Tensor
_TAU_TOL = 1e-6


def _quadratic(tau: torch.Tensor) -> torch.Tensor:
    # Sec. III-A: "we have chosen the quadratic function": 0 at both ends, 1 at tau = 0.5.
    return 4.0 * tau * (1.0 - tau)


def _constant(tau: torch.Tensor) -> torch.Tensor:
    return torch.ones_like(tau)


def _gaussian(sigma: float) -> Callable[[torch.Tensor], torch.Tensor]:
    edge = math.exp(-0.25 / (2.0 * sigma**2))

    def weight(tau: torch.Tensor) -> torch.Tensor:
        # A bell around tau = 0.5, shifted and rescaled so that w(0) = w(1) = 0 and w(0.5) = 1, like
        # the quadratic kernel but flatter in the middle and steeper near the ends for small sigma.
        g = torch.exp(-((tau - 0.5) ** 2) / (2.0 * sigma**2))
        return (g - edge) / (1.0 - edge)

    return weight


def _check_points(points: Sequence[Sequence[float]]) -> tuple[torch.Tensor, torch.Tensor]:
    try:
        pts = [(float(t), float(w)) for t, w in points]
    except (TypeError, ValueError) as err:
        raise ValueError(f"points must be a sequence of (tau, weight) pairs, got {points!r}") from err
    if len(pts) < 2:
        raise ValueError(f"points needs at least 2 (tau, weight) pairs, got {len(pts)}: {points!r}")
    taus = [t for t, _ in pts]
    if taus[0] != 0.0 or taus[-1] != 1.0 or any(b <= a for a, b in zip(taus, taus[1:], strict=False)):
        raise ValueError(
            f"points must have strictly increasing tau from 0.0 to 1.0, got taus {taus}; e.g. [(0, 0), (0.5, 1), (1, 0)]"
        )
    bad = [w for _, w in pts if not 0.0 <= w <= 1.0]
    if bad:
        raise ValueError(f"points weights must lie in [0, 1], got {bad}; theta_min/theta_max set the angle range")
    return (
        torch.tensor(taus, dtype=torch.float64),
        torch.tensor([w for _, w in pts], dtype=torch.float64),
    )


def _piecewise(xs: torch.Tensor, ys: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    def weight(tau: torch.Tensor) -> torch.Tensor:
        x = xs.to(tau.dtype)
        y = ys.to(tau.dtype)
        idx = torch.searchsorted(x, tau.contiguous(), right=True).clamp(1, len(x) - 1)
        x0, x1, y0, y1 = x[idx - 1], x[idx], y[idx - 1], y[idx]
        return y0 + (y1 - y0) * (tau - x0) / (x1 - x0)

    return weight


class TemporalVariance:
    """The temporal variance ``V(t)`` of Sec. III-A as a cone half-angle ``theta(tau)``.

    Args:
        kernel: the weight ``w(tau) in [0, 1]``:

            * ``"quadratic"`` (default, the paper's choice): ``4 tau (1 - tau)`` — ``theta_min`` at
              ``tau = 0`` and ``1``, ``theta_max`` at ``0.5``;
            * ``"constant"``: ``1`` — ``theta_max`` everywhere (set ``theta_min = theta_max`` for clarity);
            * ``"gaussian"``: a bell around ``0.5`` of width ``sigma``, rescaled to ``0`` at both ends;
            * ``"piecewise"``: linear interpolation of ``points``;
            * a callable ``tau -> w`` on tensors (values outside ``[0, 1]`` raise).
        theta_min: smallest half-angle in radians, in ``(0, pi]`` (Sec. IV: ``pi / 12``).
        theta_max: largest half-angle in radians, in ``[theta_min, pi]`` (Sec. IV: ``pi / 4``).
        points: ``[(tau, w), ...]`` with tau strictly increasing from 0 to 1; passing ``points``
            alone selects ``kernel="piecewise"``.
        sigma: width of the ``"gaussian"`` kernel.

    Calling it on a float returns a float; on a tensor of any shape, a tensor of the same shape (and
    float dtype). ``tau`` must lie in ``[0, 1]``.
    """

    def __init__(
        self,
        kernel: str | Callable[[torch.Tensor], torch.Tensor] = "quadratic",
        theta_min: float = math.pi / 12,
        theta_max: float = math.pi / 4,
        points: Sequence[Sequence[float]] | None = None,
        sigma: float = 0.2,
    ):
        check_theta_range(theta_min, theta_max)
        if points is not None and kernel == "quadratic":
            kernel = "piecewise"
        self.theta_min = float(theta_min)
        self.theta_max = float(theta_max)
        self.points = None if points is None else [(float(t), float(w)) for t, w in points]
        self.sigma = float(sigma)
        if callable(kernel):
            self.kernel = getattr(kernel, "__name__", "callable")
            self._weight = kernel
            self._user = True
            return
        self._user = False
        self.kernel = kernel
        if kernel == "quadratic":
            self._weight = _quadratic
        elif kernel == "constant":
            self._weight = _constant
        elif kernel == "gaussian":
            if not sigma > 0:
                raise ValueError(f"sigma must be > 0 for the gaussian kernel, got {sigma}")
            self._weight = _gaussian(self.sigma)
        elif kernel == "piecewise":
            if points is None:
                raise ValueError(
                    "kernel='piecewise' needs points=[(tau, weight), ...], e.g. [(0, 0), (0.5, 1), (1, 0)]"
                )
            self._weight = _piecewise(*_check_points(points))
        else:
            raise ValueError(f"unknown kernel {kernel!r}; valid kernels: {list(KERNELS)} or a callable tau -> weight")

    def weight(self, tau: TauLike) -> TauLike:
        """The kernel weight ``w(tau) in [0, 1]`` (same type and shape as ``tau``)."""
        is_float = not isinstance(tau, torch.Tensor)
        t = torch.as_tensor(tau, dtype=torch.float64) if is_float else tau
        if not t.is_floating_point():
            t = t.to(torch.get_default_dtype())
        if t.numel() and (t.min() < -_TAU_TOL or t.max() > 1 + _TAU_TOL):
            raise ValueError(
                f"tau must lie in [0, 1] (tau = t / (T - 1) along the demo), got values in [{float(t.min())}, {float(t.max())}]"
            )
        t = t.clamp(0.0, 1.0)
        w = self._weight(t)
        if not isinstance(w, torch.Tensor):
            w = torch.as_tensor(w, dtype=t.dtype).expand_as(t)
        if self._user and w.numel() and (w.min() < -_TAU_TOL or w.max() > 1 + _TAU_TOL):
            raise ValueError(
                f"kernel {self.kernel!r} returned weights in [{float(w.min())}, {float(w.max())}]; "
                "a kernel must map tau to [0, 1] (theta_min/theta_max set the angle range)"
            )
        w = w.clamp(0.0, 1.0)
        return float(w) if is_float else w

    def __call__(self, tau: TauLike) -> TauLike:
        """``theta(tau)`` in radians (same type and shape as ``tau``)."""
        w = self.weight(tau)
        return self.theta_min + (self.theta_max - self.theta_min) * w

    def config(self) -> dict:
        """A JSON-serialisable description (a callable kernel is recorded by name only)."""
        return {
            "kernel": self.kernel,
            "theta_min": self.theta_min,
            "theta_max": self.theta_max,
            "points": self.points,
            "sigma": self.sigma,
        }

    def __repr__(self) -> str:
        return (
            f"TemporalVariance(kernel={self.kernel!r}, theta_min={self.theta_min:.4f}, theta_max={self.theta_max:.4f})"
        )


def check_theta_range(theta_min: float, theta_max: float) -> None:
    """Raise ``ValueError`` unless ``0 < theta_min <= theta_max <= pi``."""
    for name, value in (("theta_min", theta_min), ("theta_max", theta_max)):
        if not isinstance(value, int | float) or math.isnan(value) or not 0.0 < value <= math.pi:
            raise ValueError(
                f"{name} must be an angle in radians in (0, pi], got {value!r}; the paper uses pi/12 and pi/4"
            )
    if theta_min > theta_max:
        raise ValueError(
            f"theta_min ({theta_min}) must be <= theta_max ({theta_max}); swap them or set them equal for a constant cone"
        )
