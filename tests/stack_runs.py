"""Synthetic stack runs (the trajectory of a ``qpvfs.hierarchy`` stack) whose events and
velocity jumps are known by construction, for the metrics, figures and report tests."""

import numpy as np

DT, NOISE = 0.01, 1e-3  # s; amplitude of the command's background flip, rad/s

#: (iteration of a step of the command, joint, size rad/s): each inside one event's transit.
JUMPS = ((55, 1, 0.25), (100, 1, 1.0), (155, 2, 0.5), (210, 1, 2.0), (250, 2, 3.0))


def ramp(N, start, stop, first, last):
    """(N,) first until ``start``, a linear ramp to ``last`` at ``stop``, ``last`` after."""
    a = np.full(N, float(first))
    a[start:stop + 1] = np.linspace(first, last, stop + 1 - start)
    a[stop + 1:] = last
    return a


def stack_run(N=600, jumps=JUMPS):
    """Four levels on a 3-joint arm, in priority order:

    - ``limits`` (joint_limits, 3 rows): inserted by a step at iteration 100, removed by a
      ramp from 200 (leaves 1 at 201) to 220; only row 1 is active (h = 1) at the step;
      row 2's h goes 0 -> 0.5 over 150..160 and back to 0 at 180 (a row's insertion);
    - ``camera`` (image_points, 2 points): point 2 leaves over 50..60 (a row's removal);
    - ``centre`` (point_centering, 2 rows): its activation steps at 120 while its h is 0
      (no weight moves: no event);
    - ``posture`` (posture, 3 rows of h = 1): inserted by a ramp over 240..260.

    The command flips q̇_0 by ±NOISE every step (the noise floor 2 NOISE / DT) and steps as
    ``jumps`` says. q stays inside [q_lower, q_upper].
    """
    t = np.arange(N) * DT
    levels = {
        "limits": ("joint_limits", np.column_stack([np.zeros(N), np.ones(N), ramp(N, 150, 160, 0.0, 0.5)]),
                   ramp(N, 200, 220, 1.0, 0.0) * (np.arange(N) >= 100)),
        "camera": ("image_points", np.column_stack([np.ones(N), np.ones(N)] + [ramp(N, 50, 60, 1.0, 0.0)] * 2),
                   np.ones(N)),
        "centre": ("point_centering", np.zeros((N, 2)), (np.arange(N) >= 120).astype(float)),
        "posture": ("posture", np.ones((N, 3)), ramp(N, 240, 260, 0.0, 1.0)),
    }
    levels["limits"][1][180:, 2] = 0.0
    qdot = np.zeros((N, 3))
    qdot[:, 0] = NOISE * (-1.0) ** np.arange(N)
    for i, joint, size in jumps:
        qdot[i:, joint] += size
    traj = {"t": t, "qdot": qdot, "secondary": np.zeros((N, 3)), "g": np.zeros((N, 3)),
            "level_names": np.array(list(levels)), "level_kinds": np.array([kind for kind, _, _ in levels.values()]),
            "q_lower": np.array([-1.0, -2.0, -0.5]), "q_upper": np.array([1.0, 2.0, 1.5]),
            "q": np.column_stack([0.9 * np.sin(t), np.linspace(-1.9, 1.9, N), np.full(N, 0.5)])}
    for number, (name, (kind, h, activation)) in enumerate(levels.items()):
        traj[f"e_{name}"] = (number + 1) * np.exp(-t)[:, None] * np.ones_like(h)
        traj[f"h_{name}"], traj[f"activation_{name}"] = h, activation
    traj["weights"] = np.hstack([traj[f"activation_{n}"][:, None] * traj[f"h_{n}"] for n in levels])
    traj["e"], traj["h"] = traj["e_camera"], traj["h_camera"]
    traj["s"], traj["error_norm"] = 0.1 + traj["e"], np.linalg.norm(traj["e"], axis=1)
    return traj
