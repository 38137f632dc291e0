"""Diagnostics, **not methods**: reward terms that read privileged simulator state, for studies of what a learned
reward misses. They never sit on the path a user runs: a run adds one through the SAC recipe's ``+diagnostic=<name>``
config group, which :func:`apply_diagnostic` applies to the reward transform that the reward spec built.

- ``oracle_lateral``: ``- w * min(||(x - x_g)_xy||, 20 mm)`` added to the reward (what lateral resolution near the
  seat is worth).
- ``oracle_rotation``: ``- w * ||theta||`` (B's rotation vector, radians) added to the reward.
- ``oracle_pose_error``: ``- w * (||x - x_g|| + 0.05 m/rad ||theta||)`` added to the reward (w=10: the pose-error
  reward, whole).
- ``oracle_progress``: Eq. (1) replaced by the ground-truth progress ``1 - gamma (||x - x_g|| + 0.05 ||theta||)``
  under the learned reward's discounts.
- ``pose_error``: the reward is ``-gamma (||x - x_g|| + 0.05 ||theta||)``, the ground-truth pose error: the ceiling
  no learned reward can be expected to beat.

All read the lap joint's policy observation (entries 0-2: B's position relative to the seat, 3-5: its rotation
vector) or its ``pose``.
"""

from tvr_rl.diagnostics.oracles import (
    DIAGNOSTICS,
    ORACLE_LATERAL_CAP,
    DiagnosticSpec,
    OracleProgress,
    OracleTerm,
    PoseErrorValue,
    apply_diagnostic,
    pose_error,
)

__all__ = [
    "DIAGNOSTICS",
    "ORACLE_LATERAL_CAP",
    "DiagnosticSpec",
    "OracleProgress",
    "OracleTerm",
    "PoseErrorValue",
    "apply_diagnostic",
    "pose_error",
]
