"""SAC's networks, loss, target updates and optimizers, from explicit arguments (TorchRL sota vocabulary)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.nn.distributions import NormalParamExtractor
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import HardUpdate, SACLoss, SoftUpdate, TargetNetUpdater

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


def _activation(name: str) -> type[nn.Module]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; valid activations: {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def make_sac_agent(
    observation_dim: int,
    action_spec: TensorSpec,
    *,
    hidden_sizes: Sequence[int] = (256, 256),
    activation: str = "relu",
    observation_key: str = "observation",
    device: str | torch.device = "cpu",
) -> tuple[ProbabilisticActor, ValueOperator]:
    """The tanh-Gaussian actor and one Q network (``SACLoss`` makes the ensemble).

    Args:
        observation_dim: size D of ``observation_key`` ``[D]``.
        action_spec: the env's bounded action spec ``[A]``.
        hidden_sizes: hidden layer widths of both networks.
        activation: ``relu``, ``tanh``, ``elu`` or ``silu``.
        observation_key: the key both networks read.
        device: where the networks' parameters live.

    Returns:
        ``(actor, qvalue)``: the actor reads ``[D]`` and writes ``action [A]`` (``loc``/``scale``
        too); the Q network reads ``action`` and ``observation_key`` and writes ``state_action_value [1]``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> actor, qvalue = make_sac_agent(18, Bounded(-1.0, 1.0, shape=(6,)), hidden_sizes=(32, 32))
        >>> from tensordict import TensorDict
        >>> actor(TensorDict({"observation": torch.zeros(4, 18)}, [4]))["action"].shape
        torch.Size([4, 6])
    """
    action_dim = action_spec.shape[-1]
    act = _activation(activation)
    actor_net = nn.Sequential(
        MLP(
            in_features=observation_dim,
            out_features=2 * action_dim,
            num_cells=list(hidden_sizes),
            activation_class=act,
            device=device,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[observation_key], out_keys=["loc", "scale"]),
        spec=action_spec.to(device),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low.to(device), "high": action_spec.space.high.to(device)},
        default_interaction_type=InteractionType.RANDOM,
        return_log_prob=False,
    )
    q_net = MLP(
        in_features=observation_dim + action_dim,
        out_features=1,
        num_cells=list(hidden_sizes),
        activation_class=act,
        device=device,
    )
    qvalue = ValueOperator(q_net, in_keys=["action", observation_key])
    return actor, qvalue


def make_loss_module(
    actor: ProbabilisticActor,
    qvalue: ValueOperator,
    action_spec: TensorSpec,
    *,
    gamma: float = 0.99,
    alpha_init: float = 1.0,
    fixed_alpha: bool = False,
    target_entropy: str | float = "auto",
    loss_function: str = "l2",
    num_qvalue_nets: int = 2,
    target_update: str = "soft",
    tau: float = 0.005,
    hard_update_interval: int = 1000,
) -> tuple[SACLoss, TargetNetUpdater]:
    """``SACLoss`` (Q-ensemble, learned temperature) and its target-network updater.

    Args:
        gamma: discount of the TD(0) target.
        alpha_init, fixed_alpha, target_entropy: the entropy temperature (``"auto"``: -A).
        loss_function: ``l2``, ``l1`` or ``smooth_l1`` for the Q regression.
        target_update: ``soft`` (Polyak, ``tau`` per update) or ``hard`` (copy every ``hard_update_interval`` updates).
    """
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    loss = SACLoss(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=num_qvalue_nets,
        loss_function=loss_function,
        delay_actor=False,
        delay_qvalue=True,
        alpha_init=alpha_init,
        fixed_alpha=fixed_alpha,
        target_entropy=target_entropy,
        action_spec=action_spec,
    )
    loss.make_value_estimator(gamma=gamma)
    if target_update == "soft":
        if not 0.0 < tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {tau}")
        updater: TargetNetUpdater = SoftUpdate(loss, tau=tau)
    elif target_update == "hard":
        updater = HardUpdate(loss, value_network_update_interval=hard_update_interval)
    else:
        raise ValueError(f"target_update must be 'soft' or 'hard', got {target_update!r}")
    return loss, updater


def make_optimizers(
    loss: SACLoss,
    *,
    lr: float = 3e-4,
    actor_lr: float | None = None,
    critic_lr: float | None = None,
    alpha_lr: float | None = None,
    weight_decay: float = 0.0,
) -> dict[str, torch.optim.Optimizer]:
    """One Adam per part, as in the sota recipe: ``{"actor", "critic", "alpha"}`` (``lr`` where a part's is None)."""
    actor_params = list(loss.actor_network_params.flatten_keys().values())
    critic_params = list(loss.qvalue_network_params.flatten_keys().values())
    return {
        "actor": torch.optim.Adam(actor_params, lr=actor_lr or lr, weight_decay=weight_decay),
        "critic": torch.optim.Adam(critic_params, lr=critic_lr or lr, weight_decay=weight_decay),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=alpha_lr or lr),
    }


def sac_update(
    loss: SACLoss, optimizers: dict[str, torch.optim.Optimizer], updater: TargetNetUpdater, batch
) -> dict[str, torch.Tensor]:
    """One gradient step on every part and one target update; returns the detached loss terms.

    The three losses are summed and back-propagated once: ``SACLoss`` already detaches the Q
    parameters inside the actor loss and the log-probabilities inside the alpha loss.
    """
    out = loss(batch)
    total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
    for opt in optimizers.values():
        opt.zero_grad(set_to_none=True)
    total.backward()
    for opt in optimizers.values():
        opt.step()
    updater.step()
    return {key: value.detach() for key, value in out.items()}
