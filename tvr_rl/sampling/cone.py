"""Cone perturbation of demo actions (Sec. III-A).

TVFS keeps every sampled action within a cosine-similarity bound of the demo action:
``cos(a_sampled, a_demo) >= cos(theta)``. :func:`cone_perturb` draws ``a_sampled`` uniformly (in
solid angle) from the spherical cap of half-angle ``theta`` around ``a_demo``, per group of action
dimensions. :class:`~tvr_rl.sampling.TemporalVariantActions` applies it to an env's actions.

Examples:
    >>> import math, torch
    >>> from tvr_rl.sampling import cone_perturb
    >>> g = torch.Generator().manual_seed(0)
    >>> a = torch.tensor([0.5, 0.0, 0.0, 0.0, 0.2, 0.0])
    >>> b, cos = cone_perturb(a, math.pi / 6, g, dims=[[0, 1, 2], [3, 4, 5]])
    >>> bool(cos >= math.cos(math.pi / 6) - 1e-6), torch.allclose(b[:3].norm(), a[:3].norm())
    (True, True)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

_EPS = 1e-9  # a group whose demo norm is below this is "zero": it stays zero (see cone_perturb)
_COS_TOL = 1e-9  # float64 slack when verifying the bound after clipping
_MAX_TRIES = 64

NormLike = str | tuple[float, float]
GeneratorLike = torch.Generator | Sequence[torch.Generator] | None


def normalize_groups(dims: Sequence[Sequence[int]] | Sequence[int] | None, action_dim: int) -> list[list[int]]:
    """Resolve ``dims`` into a list of disjoint index groups within ``[0, action_dim)``.

    ``None`` is one group of every dimension; a flat list of ints is one group; a list of lists (or
    ``slice``/``range`` objects) is one group each. Dimensions in no group are copied from the demo.
    """
    if dims is None:
        return [list(range(action_dim))]
    if isinstance(dims, slice | range) or (len(dims) > 0 and all(isinstance(d, int) for d in dims)):
        dims = [dims]
    groups = []
    for group in dims:
        if isinstance(group, slice):
            group = range(action_dim)[group]
        group = [int(i) for i in group]
        if not group:
            raise ValueError(f"empty action-dimension group in dims={dims!r}; drop it or list its indices")
        groups.append(group)
    flat = [i for g in groups for i in g]
    bad = [i for i in flat if not 0 <= i < action_dim]
    if bad:
        raise ValueError(f"dims {bad} are outside the action's {action_dim} dimensions (valid 0..{action_dim - 1})")
    if len(set(flat)) != len(flat):
        raise ValueError(f"dims groups must be disjoint, got {groups}; list each action dimension at most once")
    return groups


def _check_finite(action: torch.Tensor) -> None:
    if action.is_floating_point() and not bool(torch.isfinite(action).all()):
        bad = (~torch.isfinite(action)).nonzero()[0].tolist()
        raise ValueError(
            f"demo actions must be finite, got {float(action[tuple(bad)])} at index {bad}; "
            "the demo is corrupted, record it again"
        )


def _rand(shape, generator, dtype=torch.float64) -> torch.Tensor:
    return torch.rand(shape, generator=generator, dtype=dtype)


def sample_cap_cosine(n: int, theta: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Cosines of directions drawn uniformly (in solid angle) from a cap of half-angle ``theta`` on S^(n-1).

    The polar angle ``phi`` of a uniform point on ``S^(n-1)`` has density ``∝ sin(phi)^(n-2)``, so
    drawing ``phi`` uniformly would crowd samples near the axis for ``n > 2``. We draw ``phi`` by
    rejection against that density (exact; for ``n = 3`` the cosine is uniform, used directly).

    Args:
        n: dimension of the group (the sphere is ``S^(n-1)``), ``n >= 1``.
        theta: cap half-angles ``[*B]`` in ``[0, pi]`` (float64).
        generator: source of randomness.

    Returns:
        ``cos(phi)`` of shape ``[*B]`` (float64).
    """
    theta = theta.to(torch.float64)
    if n == 1:
        # S^0 = {-1, +1}: only the demo's own sign lies within theta < pi; at theta = pi, a fair coin.
        flip = (theta >= math.pi) & (_rand(theta.shape, generator) < 0.5)
        return torch.where(flip, -1.0, 1.0).to(torch.float64)
    if n == 3:
        u = _rand(theta.shape, generator)
        return 1.0 - u * (1.0 - torch.cos(theta))
    phi = torch.zeros_like(theta)
    todo = torch.ones_like(theta, dtype=torch.bool)
    bound = torch.sin(theta.clamp(max=math.pi / 2)).clamp(min=1e-300)
    while bool(todo.any()):
        cand = _rand(theta.shape, generator) * theta
        accept = (_rand(theta.shape, generator) <= (torch.sin(cand) / bound) ** (n - 2)) | (theta <= 1e-12)
        take = todo & accept
        phi = torch.where(take, cand, phi)
        todo = todo & ~accept
    return torch.cos(phi)


def _unit_orthogonal(u: torch.Tensor, generators: Sequence, active: Sequence[int]) -> torch.Tensor:
    """Uniformly random unit vectors orthogonal to the unit rows of ``u [B, *R, n]`` (``n >= 2``).

    Row block ``b`` draws from ``generators[b]``, and only the blocks in ``active`` draw (the others get
    zeros). A block whose draw is (numerically) parallel to ``u`` somewhere draws again, alone, so a
    block draws exactly the same numbers whichever other blocks share its batch.
    """
    if not bool(torch.isfinite(u).all()):  # NaN never passes the norm test below: the loop would never end
        raise ValueError("_unit_orthogonal got non-finite directions (NaN/inf demo actions); check the demo")
    g = torch.zeros(u.shape, dtype=torch.float64)
    for b in active:
        g[b] = torch.randn(u.shape[1:], generator=generators[b], dtype=torch.float64)
    v = g - (g * u).sum(-1, keepdim=True) * u
    norm = v.norm(dim=-1, keepdim=True)
    for b in active:
        while not bool((norm[b] > 1e-12).all()):
            g_b = torch.randn(u.shape[1:], generator=generators[b], dtype=torch.float64)
            v[b] = g_b - (g_b * u[b]).sum(-1, keepdim=True) * u[b]
            norm[b] = v[b].norm(dim=-1, keepdim=True)
    return v / norm


def _fit_in_box(
    a_new: torch.Tensor, a_demo: torch.Tensor, low: torch.Tensor, high: torch.Tensor, origin_inside: bool | None = None
) -> torch.Tensor:
    """Bring ``a_new`` inside ``[low, high]`` without leaving the cone around ``a_demo``.

    If the box holds the origin (the usual ``[-1, 1]``), the group is scaled toward the origin: its
    direction, hence its cosine to the demo action, is unchanged and only its norm shrinks. Otherwise
    it moves along the segment toward ``a_demo`` (which is inside the box): every point of that
    segment is at an angle to ``a_demo`` no larger than ``a_new``'s, so the bound still holds.
    """
    over = torch.where(a_new > high, (high / a_new), torch.ones_like(a_new))
    under = torch.where(a_new < low, (low / a_new), torch.ones_like(a_new))
    if origin_inside is None:
        origin_inside = bool((low <= 0).all() and (high >= 0).all())
    if origin_inside:
        scale = torch.minimum(over, under).amin(-1, keepdim=True).clamp(0.0, 1.0)
        return a_new * scale
    delta = a_new - a_demo
    safe = delta.abs() > 1e-15
    lam_hi = torch.where(safe & (a_new > high), (high - a_demo) / delta.where(safe, 1.0), 1.0)
    lam_lo = torch.where(safe & (a_new < low), (low - a_demo) / delta.where(safe, 1.0), 1.0)
    lam = torch.minimum(lam_hi, lam_lo).amin(-1, keepdim=True).clamp(0.0, 1.0)
    return a_demo + lam * delta


def _cosine(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    na, nb = a.norm(dim=-1), b.norm(dim=-1)
    cos = (a * b).sum(-1) / (na * nb).clamp(min=1e-300)
    # A zero demo group stays zero: report it as perfectly aligned.
    return torch.where((na < _EPS) | (nb < _EPS), torch.ones_like(cos), cos.clamp(-1.0, 1.0))


def _as_bound(value: float | Sequence[float] | torch.Tensor, action_dim: int) -> torch.Tensor:
    return torch.as_tensor(value, dtype=torch.float64).expand(action_dim).clone()


def cone_perturb(
    action: torch.Tensor,
    theta: float | torch.Tensor,
    generator: GeneratorLike = None,
    *,
    dims: Sequence[Sequence[int]] | Sequence[int] | None = None,
    norm: NormLike = "preserve",
    low: float | Sequence[float] | torch.Tensor = -1.0,
    high: float | Sequence[float] | torch.Tensor = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample actions within the cone of half-angle ``theta`` around ``action`` (Sec. III-A).

    For each group of dimensions ``g`` in ``dims`` the sampled ``a'[g]`` satisfies
    ``cos(a'[g], action[g]) >= cos(theta)``, its direction uniform over that spherical cap (uniform in
    solid angle, not in angle). Dimensions in no group (e.g. the door's gripper) are copied.

    Behaviour at the edges:

    * the demo action is first clipped to ``[low, high]``;
    * a group whose demo part is zero (norm < 1e-9) stays zero and counts as ``cos = 1``: there is
      no direction to perturb around;
    * a one-dimensional group keeps its sign (the only direction within ``theta < pi``);
    * if the sample leaves ``[low, high]``, the group is scaled toward the origin (direction kept, so
      the bound holds exactly; only the norm shrinks), or — if the box excludes the origin — moved
      toward the demo action. The bound is then verified and any violating sample redrawn.

    Args:
        action: demo actions ``[*B, A]``.
        theta: half-angles in radians, a float or a tensor broadcastable to ``[*B]`` (a trailing
            singleton dimension ``[*B, 1]`` is accepted), each in ``[0, pi]``.
        generator: a ``torch.Generator`` for reproducibility (``None``: the global RNG), or a sequence
            of ``B`` generators for ``action [B, *R, A]``: block ``action[b]`` then draws from
            ``generator[b]`` exactly the numbers ``cone_perturb(action[b], theta[b], generator[b])``
            draws alone, whatever the other blocks (TVFS draws a seed state's ``N`` branches this way,
            in one pass, each from its own generator).
        dims: action-dimension groups perturbed independently, e.g. ``[[0, 1, 2], [3, 4, 5]]`` for
            translation and rotation; ``None``: one group of all dimensions.
        norm: ``"preserve"`` keeps each group's norm; ``(lo, hi)`` scales it by a factor drawn
            uniformly from ``[lo, hi]`` (``0 <= lo <= hi``), before the bound clipping.
        low, high: action bounds (scalars or ``[A]``).

    Returns:
        ``(sampled, cos_sim)``: ``sampled [*B, A]`` in ``action``'s dtype, and ``cos_sim [*B]`` the
        smallest realised cosine over the groups (``1`` for zero groups or no groups).
    """
    if action.ndim == 0:
        raise ValueError("action must have a trailing action dimension [*B, A], got a scalar")
    batch, action_dim = action.shape[:-1], action.shape[-1]
    groups, bounds = cone_options(dims, norm, low, high, action_dim)
    theta_t = torch.as_tensor(theta, dtype=torch.float64)
    if theta_t.ndim == len(batch) + 1 and theta_t.shape[-1] == 1:
        theta_t = theta_t.squeeze(-1)
    theta_t = theta_t.expand(batch).clone()
    if theta_t.numel() and (bool(theta_t.min() < 0) or bool(theta_t.max() > math.pi)):
        raise ValueError(
            f"theta must lie in [0, pi] radians, got values in [{float(theta_t.min())}, {float(theta_t.max())}]"
        )
    _check_finite(action)
    demo = action.detach().to(torch.float64).clamp(bounds[0], bounds[1])
    one = generator is None or isinstance(generator, torch.Generator)
    if one:  # one block of the whole batch
        demo, theta_t, generators = demo.unsqueeze(0), theta_t.unsqueeze(0), [generator]
    else:
        generators = list(generator)
        if len(batch) == 0 or len(generators) != batch[0]:
            raise ValueError(
                f"a sequence of generators needs one per leading entry of action [B, *R, A], got {len(generators)} "
                f"for action of shape {tuple(action.shape)}"
            )
    out, cos_min = _perturb(demo, theta_t, generators, groups, norm, bounds)
    if one:
        out, cos_min = out[0], cos_min[0]
    return out.to(action.dtype), cos_min.to(action.dtype if action.is_floating_point() else torch.float32)


def cone_options(
    dims, norm: NormLike, low, high, action_dim: int
) -> tuple[list[list[int]], tuple[torch.Tensor, torch.Tensor, bool]]:
    """The checked options of :func:`cone_perturb`: the groups and ``(low [A], high [A], origin inside the box)``.

    Raises ``ValueError`` for bad ``dims``, ``norm`` or bounds (what :func:`cone_perturb` would raise).
    """
    groups = normalize_groups(dims, action_dim)
    if norm != "preserve":
        try:
            lo, hi = (float(x) for x in norm)
        except (TypeError, ValueError) as err:
            raise ValueError(f"norm must be 'preserve' or a (lo, hi) range of scale factors, got {norm!r}") from err
        if not 0.0 <= lo <= hi:
            raise ValueError(f"norm range must satisfy 0 <= lo <= hi, got {norm!r}; e.g. (0.8, 1.2)")
    low_t, high_t = _as_bound(low, action_dim), _as_bound(high, action_dim)
    if bool((low_t > high_t).any()):
        raise ValueError(f"low must be <= high in every dimension, got low={low}, high={high}")
    return groups, (low_t, high_t, bool((low_t <= 0).all() and (high_t >= 0).all()))


def _perturb(
    demo: torch.Tensor,
    theta: torch.Tensor,
    generators: Sequence,
    groups: list[list[int]],
    norm: NormLike,
    bounds: tuple[torch.Tensor, torch.Tensor, bool],
) -> tuple[torch.Tensor, torch.Tensor]:
    """The draws of :func:`cone_perturb` for ``B`` blocks at once, block ``b`` drawing from ``generators[b]``.

    ``demo [B, *R, A]`` float64, already clipped; ``theta [B, *R]`` float64, checked; ``bounds`` is
    ``(low [A], high [A], origin inside the box)``. Every block draws exactly the numbers it would draw
    alone, in the same order, and its rows go through the same element-wise arithmetic, so the result
    of a block does not depend on the others (``tests/sampling/test_cone.py`` checks this against a
    block-by-block reference). Returns ``(sampled [B, *R, A], cos_min [B, *R])``.
    """
    low_t, high_t, origin_inside = bounds
    lo, hi = (0.0, 0.0) if norm == "preserve" else (float(x) for x in norm)
    blocks = range(demo.shape[0])
    out = demo.clone()
    cos_min = torch.ones(theta.shape, dtype=torch.float64)
    cos_bound = torch.cos(theta) - _COS_TOL
    for group in groups:
        a = demo[..., group]
        g_low, g_high = low_t[group], high_t[group]
        r = a.norm(dim=-1, keepdim=True)
        zero = r.squeeze(-1) < _EPS
        u = a / r.clamp(min=_EPS)
        u_draw = torch.where(zero.unsqueeze(-1), torch.ones_like(u) / len(group) ** 0.5, u)
        result = a.clone()
        todo = ~zero
        for _ in range(_MAX_TRIES):
            # A block with nothing left to draw stops drawing, exactly as it would alone.
            active = [b for b in blocks if bool(todo[b].any())]
            if not active:
                break
            c = torch.ones(theta.shape, dtype=torch.float64)
            for b in active:
                c[b] = sample_cap_cosine(len(group), theta[b], generators[b])
            c = c.unsqueeze(-1)
            if len(group) == 1:
                direction = c * u
            else:
                v = _unit_orthogonal(u_draw, generators, active)
                direction = c * u + torch.sqrt((1.0 - c * c).clamp(min=0.0)) * v
            if norm == "preserve":
                radius = r
            else:
                scale = torch.zeros(r.shape, dtype=torch.float64)
                for b in active:
                    scale[b] = _rand(r.shape[1:], generators[b])
                radius = r * (lo + (hi - lo) * scale)
            cand = _fit_in_box(radius * direction, a, g_low, g_high, origin_inside).clamp(g_low, g_high)
            ok = _cosine(cand, a) >= cos_bound
            take = todo & ok
            result = torch.where(take.unsqueeze(-1), cand, result)
            todo = todo & ~ok
        # Whatever could not be drawn within the bound in _MAX_TRIES (never seen in practice) keeps
        # the demo action, which trivially satisfies it.
        result = torch.where(todo.unsqueeze(-1), a, result)
        out[..., group] = result
        cos_min = torch.minimum(cos_min, _cosine(result, a))
    return out, cos_min
