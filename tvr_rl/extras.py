"""Optional dependencies: the extras of ``pyproject.toml``, and the one-line error when a module of one is missing.

The core install (``pip install -e .``) serves the lap joint (PyBullet) end to end; the door's simulator stack
(``[door]``), the wandb and TensorBoard mirrors (``[wandb]``, ``[tensorboard]``) and the Ray collector (``[ray]``)
are extras.

Examples:
    >>> try:
    ...     import not_installed_simulator  # noqa: F401
    ... except ModuleNotFoundError as err:
    ...     print(missing_extra(err.name, "door", "the door task"))
    the door task needs not_installed_simulator, which is not installed; pip install -e ".[door]"
"""

from __future__ import annotations


class MissingExtraError(ModuleNotFoundError):
    """A module of an optional extra is not installed; the message names the ``pip install`` that fixes it."""


def missing_extra(module: str | None, extra: str, what: str, instead: str | None = None) -> MissingExtraError:
    """The error for ``module`` of ``extra`` missing: ``what`` needs it, and the ``pip install`` of the extra.

    Args:
        module: the module that failed to import (``err.name`` of the ``ModuleNotFoundError``).
        extra: the ``pyproject.toml`` extra that installs it.
        what: the feature that needs it, e.g. ``"the door task (tvr_rl.envs.door)"``.
        instead: another way out, appended as ``(or ...)``, e.g. ``"use logger=csv"``.

    Raise it ``from None``: the message says all there is to say.
    """
    tail = f" (or {instead})" if instead else ""
    return MissingExtraError(
        f'{what} needs {module}, which is not installed; pip install -e ".[{extra}]"{tail}', name=module
    )
