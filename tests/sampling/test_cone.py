"""cone_perturb: the cosine bound (property tests), uniformity on the cap, edge cases, and per-branch
generators that draw exactly what a plain branch-by-branch implementation (kept here as the reference) draws."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tvr_rl.sampling import TemporalVariance, cone_perturb, normalize_groups, sample_cap_cosine
from tvr_rl.sampling.cone import _COS_TOL, _EPS, _MAX_TRIES, _as_bound, _cosine, _fit_in_box

GROUPS = [[0, 1, 2], [3, 4, 5]]
TOL = 1e-5  # float32 round-off on the realised cosine


def _group_cos(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = a.double(), b.double()
    return (a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1)).clamp(min=1e-300)


actions = st.lists(st.floats(-1.0, 1.0, width=32), min_size=6, max_size=6)
thetas = st.floats(0.0, math.pi, exclude_min=False)


@settings(max_examples=150, deadline=None)
@given(action=actions, theta=thetas, seed=st.integers(0, 2**31 - 1), grouped=st.booleans())
def test_sample_stays_in_cone_and_bounds(action, theta, seed, grouped):
    a = torch.tensor(action, dtype=torch.float32)
    dims = GROUPS if grouped else None
    b, cos = cone_perturb(a, theta, torch.Generator().manual_seed(seed), dims=dims)
    assert b.shape == a.shape and b.dtype == a.dtype
    assert bool((b >= -1).all() and (b <= 1).all())
    for group in dims or [list(range(6))]:
        ag, bg = a[group], b[group]
        if ag.double().norm() < 1e-9:
            assert torch.equal(bg, ag)  # a zero group stays zero
        else:
            assert _group_cos(bg, ag) >= math.cos(theta) - TOL
            assert _group_cos(bg, ag) >= cos - TOL  # the reported cosine is the smallest over the groups
    assert cos >= math.cos(theta) - TOL


@settings(max_examples=60, deadline=None)
@given(
    action=actions,
    theta=st.floats(0.01, math.pi / 2),
    seed=st.integers(0, 2**31 - 1),
    lo=st.floats(-0.5, 0.0),
    hi=st.floats(0.1, 0.6),
)
def test_asymmetric_bounds_still_hold(action, theta, seed, lo, hi):
    a = torch.tensor(action, dtype=torch.float32).clamp(lo, hi)
    b, cos = cone_perturb(a, theta, torch.Generator().manual_seed(seed), dims=GROUPS, low=lo, high=hi)
    assert bool((b >= lo - 1e-6).all() and (b <= hi + 1e-6).all())
    assert cos >= math.cos(theta) - TOL


def test_norm_preserved_inside_bounds_and_scaled_on_request():
    g = torch.Generator().manual_seed(0)
    a = torch.tensor([0.3, -0.2, 0.1, 0.05, 0.0, -0.1]).expand(500, 6)
    b, _ = cone_perturb(a, math.pi / 4, g, dims=GROUPS)
    torch.testing.assert_close(b[:, :3].norm(dim=-1), a[:, :3].norm(dim=-1))
    torch.testing.assert_close(b[:, 3:].norm(dim=-1), a[:, 3:].norm(dim=-1))
    b, cos = cone_perturb(a, math.pi / 4, g, dims=GROUPS, norm=(0.5, 1.5))
    ratio = b[:, :3].norm(dim=-1) / a[:, :3].norm(dim=-1)
    assert 0.5 - 1e-5 <= ratio.min() < 0.7 and 1.3 < ratio.max() <= 1.5 + 1e-5
    assert bool((cos >= math.cos(math.pi / 4) - TOL).all())


def test_clipping_keeps_direction():
    # Near a corner of the box a preserved-norm sample leaves [-1, 1]: it is scaled back, not clipped.
    a = torch.tensor([0.99, 0.99, 0.0]).expand(2000, 3)
    b, cos = cone_perturb(a, math.pi / 4, torch.Generator().manual_seed(1))
    assert bool((b.abs() <= 1).all())
    assert bool((cos >= math.cos(math.pi / 4) - TOL).all())
    assert (b.norm(dim=-1) < a.norm(dim=-1) - 1e-3).any()  # some were shrunk


def test_zero_action_and_zero_group_stay_zero():
    g = torch.Generator().manual_seed(0)
    b, cos = cone_perturb(torch.zeros(6), math.pi / 4, g, dims=GROUPS)
    assert torch.equal(b, torch.zeros(6)) and cos.item() == 1.0
    a = torch.tensor([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    b, cos = cone_perturb(a, math.pi / 4, g, dims=GROUPS)
    assert torch.equal(b[3:], torch.zeros(3)) and not torch.equal(b[:3], a[:3])
    assert cos.item() < 1.0


def test_ungrouped_dims_are_copied_door_gripper():
    a = torch.tensor([0.2, 0.1, -0.3, 0.0, 0.1, 0.2, -1.0])  # door: last dim = gripper
    b, _ = cone_perturb(a.expand(100, 7), math.pi / 4, torch.Generator().manual_seed(0), dims=GROUPS)
    assert bool((b[:, 6] == -1.0).all())


def test_theta_zero_is_the_demo_action_and_one_dim_keeps_sign():
    a = torch.tensor([0.4, -0.3, 0.2, 0.1, 0.0, 0.7])
    b, cos = cone_perturb(a, 0.0, torch.Generator().manual_seed(0), dims=GROUPS)
    torch.testing.assert_close(b, a)
    b, _ = cone_perturb(torch.tensor([[-0.4]]).expand(50, 1), math.pi / 2, torch.Generator().manual_seed(0))
    assert bool((b == -0.4).all())


def test_per_sample_theta_and_deterministic_generator():
    a = torch.rand(64, 6, generator=torch.Generator().manual_seed(3)) * 2 - 1
    theta = torch.linspace(0.05, 1.0, 64)
    b1, c1 = cone_perturb(a, theta, torch.Generator().manual_seed(7), dims=GROUPS)
    b2, c2 = cone_perturb(a, theta.unsqueeze(-1), torch.Generator().manual_seed(7), dims=GROUPS)
    assert torch.equal(b1, b2) and torch.equal(c1, c2)
    assert bool((c1 >= torch.cos(theta) - TOL).all())


@pytest.mark.parametrize("n", [2, 3, 6])
def test_uniform_in_solid_angle_not_in_angle(n):
    """The polar angle of a uniform cap sample has density ∝ sin^(n-2): compare its CDF (KS distance)."""
    theta = math.pi / 3
    cos = sample_cap_cosine(n, torch.full((20000,), theta, dtype=torch.float64), torch.Generator().manual_seed(0))
    phi = np.sort(np.arccos(np.clip(cos.numpy(), -1, 1)))
    grid = np.linspace(0, theta, 4001)
    pdf = np.sin(grid) ** (n - 2)
    cdf = np.concatenate([[0], np.cumsum((pdf[1:] + pdf[:-1]) / 2 * np.diff(grid))])
    cdf /= cdf[-1]
    empirical = np.arange(1, len(phi) + 1) / len(phi)
    ks = np.abs(np.interp(phi, grid, cdf) - empirical).max()
    assert ks < 0.015, f"KS distance {ks:.4f} for n={n}"
    assert phi.max() <= theta + 1e-12


def test_directions_are_isotropic_around_the_axis():
    a = torch.tensor([0.0, 0.0, 0.5]).expand(20000, 3)
    b, _ = cone_perturb(a, math.pi / 4, torch.Generator().manual_seed(0))
    lateral = b[:, :2]
    assert lateral.mean(0).abs().max() < 0.01  # no preferred side
    torch.testing.assert_close(lateral[:, 0].var(), lateral[:, 1].var(), rtol=0.05, atol=0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dims": [[0, 1], [1, 2]]}, "disjoint"),
        ({"dims": [[0, 9]]}, "outside the action's 6 dimensions"),
        ({"norm": (1.5, 0.5)}, "0 <= lo <= hi"),
        ({"norm": "keep"}, "'preserve' or a \\(lo, hi\\)"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cone_perturb(torch.ones(6) * 0.1, 0.3, **kwargs)
    with pytest.raises(ValueError, match="theta must lie in \\[0, pi\\]"):
        cone_perturb(torch.ones(6) * 0.1, 4.0)


# ----------------------------------------------------------------------------- per-branch generators
def _unit_orthogonal_alone(u: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    while True:
        g = torch.randn(u.shape, generator=generator, dtype=torch.float64)
        v = g - (g * u).sum(-1, keepdim=True) * u
        norm = v.norm(dim=-1, keepdim=True)
        if bool((norm > 1e-12).all()):
            return v / norm


def reference_cone_perturb(action, theta, generator, *, dims=None, norm="preserve", low=-1.0, high=1.0):
    """The cone draws of one branch alone, written plainly (the package draws every branch of a seed state
    in one pass, each from its own generator; it must draw exactly these numbers)."""
    action_dim = action.shape[-1]
    groups = normalize_groups(dims, action_dim)
    theta_t = torch.as_tensor(theta, dtype=torch.float64).expand(action.shape[:-1]).clone()
    lo, hi = (0.0, 0.0) if norm == "preserve" else norm
    low_t, high_t = _as_bound(low, action_dim), _as_bound(high, action_dim)
    origin_inside = bool((low_t <= 0).all() and (high_t >= 0).all())
    demo = action.to(torch.float64).clamp(low_t, high_t)
    out, cos_min = demo.clone(), torch.ones(theta_t.shape, dtype=torch.float64)
    for group in groups:
        a, g_low, g_high = demo[..., group], low_t[group], high_t[group]
        r = a.norm(dim=-1, keepdim=True)
        zero = r.squeeze(-1) < _EPS
        u = a / r.clamp(min=_EPS)
        result, todo = a.clone(), ~zero
        for _ in range(_MAX_TRIES):
            if not bool(todo.any()):
                break
            c = sample_cap_cosine(len(group), theta_t, generator).unsqueeze(-1)
            if len(group) == 1:
                direction = c * u
            else:
                v = _unit_orthogonal_alone(
                    torch.where(zero.unsqueeze(-1), torch.ones_like(u) / len(group) ** 0.5, u), generator
                )
                direction = c * u + torch.sqrt((1.0 - c * c).clamp(min=0.0)) * v
            radius = (
                r
                if norm == "preserve"
                else r * (lo + (hi - lo) * torch.rand(r.shape, generator=generator, dtype=torch.float64))
            )
            cand = _fit_in_box(radius * direction, a, g_low, g_high, origin_inside).clamp(g_low, g_high)
            ok = _cosine(cand, a) >= torch.cos(theta_t) - _COS_TOL
            result = torch.where((todo & ok).unsqueeze(-1), cand, result)
            todo = todo & ~ok
        result = torch.where(todo.unsqueeze(-1), a, result)
        out[..., group] = result
        cos_min = torch.minimum(cos_min, _cosine(result, a))
    return out.to(action.dtype), cos_min.to(action.dtype)


@pytest.mark.parametrize(
    ("dims", "norm", "low", "high"),
    [
        (GROUPS, "preserve", -1.0, 1.0),
        ([[0, 1], [2, 3, 4, 5], [6]], (0.5, 1.5), -1.0, 1.0),  # a 2-D group (rejection sampling), a 1-D one
        (None, "preserve", [0.1] * 7, [1.0] * 7),  # a box without the origin: moved toward the demo, redraws
    ],
)
def test_branches_drawn_together_equal_branches_drawn_alone(dims, norm, low, high):
    """All branches of a seed state are drawn in one pass; each still gets exactly its own numbers, bit for bit."""
    g = torch.Generator().manual_seed(7)
    actions = torch.rand(6, 9, 7, generator=g) * 2.4 - 1.2
    actions[1, :, :3] = 0.0  # a zero group
    actions[2, 0] = 0.0  # a zero action
    taus = torch.rand(6, 9, generator=g)
    taus[3] = 0.5
    theta = TemporalVariance()(taus.double())
    opts = {"dims": dims, "norm": norm, "low": low, "high": high}
    together, cos = cone_perturb(actions, theta, [torch.Generator().manual_seed(100 + b) for b in range(6)], **opts)
    for b in range(6):
        expected, expected_cos = reference_cone_perturb(
            actions[b], theta[b], torch.Generator().manual_seed(100 + b), **opts
        )
        assert torch.equal(together[b], expected) and torch.equal(cos[b], expected_cos)
        alone, alone_cos = cone_perturb(actions[b], theta[b], torch.Generator().manual_seed(100 + b), **opts)
        assert torch.equal(alone, expected) and torch.equal(alone_cos, expected_cos)
    with pytest.raises(ValueError, match="one per leading entry"):
        cone_perturb(actions, theta, [torch.Generator()] * 5, **opts)


def test_orthogonal_redraw_is_per_branch(monkeypatch):
    """A draw parallel to the demo direction is drawn again for that branch alone, as the branch alone would."""
    real_randn, calls = torch.randn, {"n": 0}

    def first_draw_parallel(shape, *, generator=None, dtype=None):  # consumes its numbers, returns the axis
        calls["n"] += 1
        out = real_randn(shape, generator=generator, dtype=dtype)
        return torch.tensor([0.0, 0.0, 1.0], dtype=dtype).expand(shape).clone() if calls["n"] == 1 else out

    a = torch.tensor([[[0.0, 0.0, 0.5]], [[0.3, 0.0, 0.4]]])
    monkeypatch.setattr(torch, "randn", first_draw_parallel)
    together, _ = cone_perturb(a, 0.5, [torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)])
    calls["n"] = 0
    expected0, _ = reference_cone_perturb(a[0], 0.5, torch.Generator().manual_seed(0))
    monkeypatch.undo()
    expected1, _ = reference_cone_perturb(a[1], 0.5, torch.Generator().manual_seed(1))
    assert torch.equal(together[0], expected0) and torch.equal(together[1], expected1)
    assert bool(torch.isfinite(together).all())
