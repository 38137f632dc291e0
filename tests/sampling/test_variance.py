"""TemporalVariance: the kernels' values at tau = 0, 0.5, 1, shapes and types, and bad options (Sec. III-A)."""

from __future__ import annotations

import math

import pytest
import torch

from tvr_rl.sampling import KERNELS, TemporalVariance

LO, HI = math.pi / 12, math.pi / 4


@pytest.mark.parametrize(
    ("kernel", "kwargs", "expected"),
    [
        ("quadratic", {}, (LO, HI, LO)),
        ("constant", {}, (HI, HI, HI)),
        ("gaussian", {}, (LO, HI, LO)),
        ("piecewise", {"points": [(0, 0), (0.5, 1), (1, 0)]}, (LO, HI, LO)),
        (
            "piecewise",
            {"points": [(0, 1), (0.25, 0), (1, 0.5)]},
            (HI, LO + (HI - LO) * (0.25 / 0.75 * 0.5), LO + (HI - LO) * 0.5),
        ),
    ],
)
def test_kernel_values_at_start_middle_end(kernel, kwargs, expected):
    v = TemporalVariance(kernel, LO, HI, **kwargs)
    for tau, want in zip((0.0, 0.5, 1.0), expected, strict=True):
        assert v(tau) == pytest.approx(want, abs=1e-12)


def test_quadratic_is_the_papers_formula():
    v = TemporalVariance()
    tau = torch.linspace(0, 1, 11, dtype=torch.float64)
    torch.testing.assert_close(v(tau), LO + (HI - LO) * 4 * tau * (1 - tau))
    assert (v.theta_min, v.theta_max) == (LO, HI)  # Sec. IV defaults


def test_callable_kernel_and_points_alone():
    v = TemporalVariance(lambda t: t, 0.1, 0.5)
    assert v(0.0) == pytest.approx(0.1) and v(1.0) == pytest.approx(0.5) and v(0.5) == pytest.approx(0.3)
    assert TemporalVariance(points=[(0, 0), (1, 1)]).kernel == "piecewise"


@pytest.mark.parametrize("kernel", [*[k for k in KERNELS if k != "piecewise"], "piecewise"])
def test_floats_and_tensors(kernel):
    v = TemporalVariance(kernel, points=[(0, 0.2), (0.7, 1), (1, 0)] if kernel == "piecewise" else None)
    assert isinstance(v(0.3), float)
    tau = torch.rand(4, 5, generator=torch.Generator().manual_seed(0))
    out = v(tau)
    assert out.shape == tau.shape and out.dtype == tau.dtype
    assert bool((out >= LO - 1e-6).all() and (out <= HI + 1e-6).all())
    assert out[1, 2].item() == pytest.approx(v(float(tau[1, 2])), abs=1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kernel": "cubic"}, "unknown kernel 'cubic'"),
        ({"theta_min": 0.5, "theta_max": 0.2}, r"theta_min \(0.5\) must be <= theta_max \(0.2\)"),
        ({"theta_min": 0.0}, "theta_min must be an angle in radians in \\(0, pi\\], got 0.0"),
        ({"theta_max": 4.0}, "theta_max must be an angle in radians in \\(0, pi\\], got 4.0"),
        ({"kernel": "piecewise"}, "needs points"),
        ({"points": [(0, 0), (0.5, 2), (1, 0)]}, "weights must lie in \\[0, 1\\]"),
        ({"points": [(0.1, 0), (1, 0)]}, "strictly increasing tau from 0.0 to 1.0"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TemporalVariance(**kwargs)


def test_tau_outside_unit_interval_and_bad_callable():
    with pytest.raises(ValueError, match="tau must lie in \\[0, 1\\]"):
        TemporalVariance()(1.5)
    with pytest.raises(ValueError, match="must map tau to \\[0, 1\\]"):
        TemporalVariance(lambda t: 2 * t)(torch.tensor([1.0]))
