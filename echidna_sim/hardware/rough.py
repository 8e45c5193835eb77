"""The realism level's contact in a compiled MuJoCo field (``physics/field.py`` holds one):
each spine's Mindlin shear stiffness at its own preload and the damping of its rocking on it,
its friction from the map at the ball's contact point times the cycle's scatter, the piezo's
amplitude jitter, and the slow drift of the gains (``realism.py`` has the physics and the
values).

The ball's lowest point in ball coordinates is ``R^T (0, 0, -r)`` with ``R`` the pivot joint's
rotation; its two tangential coordinates (um on the ball's surface) are where the friction map
is read.  Every spine draws from its own generator, seeded by its ``scatter_seed``, the same
numbers whatever the values of the spreads and whichever other spines share its field: a
spine's scatter and drift are its own.
"""

from __future__ import annotations

import numpy as np

from echidna_sim.hardware.realism import SHEAR_JOINTS, mindlin_stiffness_n_per_m

__all__ = ["RoughContact"]


class RoughContact:
    """The rough contact of the ``n`` spines of a compiled ``model`` (names ``s{i}_...``)."""

    def __init__(self, model, params, preset, pivot_dof: np.ndarray):
        self.model, self.params = model, params
        self.realism = r = preset.realism.applied()
        n = self.n = params.n
        self.qpivot = np.array([model.joint(f"s{i}_pivot").qposadr[0] for i in range(n)])
        self.pair = np.array([model.pair(f"s{i}_drive").id for i in range(n)])
        self.radius_um = preset.geometry.ball_radius_mm * 1e3
        self.rngs = [np.random.default_rng(int(v)) for v in params.scatter_seed]
        self.log_gain_drift = np.zeros((n, params.gain.shape[1]))
        self.shear_stiffness_n_per_m = np.full(n, np.inf)
        self.pad_dofs = None  # the rigid seat has no pad slides
        # a spine drawn without spreads (``ideal_spine_params``) has no map: friction is uniform
        self.has_map = np.any(params.friction_map_k != 0, axis=(1, 2))
        if r.seat == "mindlin":
            self._seat(preset, pivot_dof)

    def _seat(self, preset, pivot_dof: np.ndarray) -> None:
        m, r, p = self.model, self.realism, self.params
        rb = preset.geometry.ball_radius_mm * 1e-3
        k = mindlin_stiffness_n_per_m(p.preload_n, rb, r)
        self.shear_stiffness_n_per_m = k
        for name in SHEAR_JOINTS:
            m.jnt_stiffness[[m.joint(f"s{i}_{name}").id for i in range(self.n)]] = k
        self.pad_dofs = np.array(  # [N, 2] the pad's two slides
            [[m.joint(f"s{i}_{name}").dofadr[0] for name in SHEAR_JOINTS] for i in range(self.n)]
        )
        for i in range(self.n):  # the rocking mode: k r^2 against the inertia about the pivot
            b = m.body(f"s{i}_spine").id
            inertia = float(np.max(m.body_inertia[b])) + float(m.body_mass[b]) * float(
                np.sum(m.body_ipos[b] ** 2)
            )
            c = 2.0 * r.rocking_damping_ratio * np.sqrt(k[i] * rb**2 * inertia)
            m.dof_damping[pivot_dof[i] : pivot_dof[i] + 3] = c

    def contact_point_um(self, data, idx: np.ndarray) -> np.ndarray:
        """The ball's lowest point in ball coordinates (tangential, um) of spines ``idx``."""
        w, x, y, z = data.qpos[self.qpivot[idx, None] + np.arange(4)].T
        return -self.radius_um * np.stack([2 * (x * z - w * y), 2 * (y * z + w * x)], axis=1)

    def friction_map(self, idx: np.ndarray, uv_um: np.ndarray) -> np.ndarray:
        """The friction map's factor (mean 1) of spines ``idx`` at ball points ``uv_um``."""
        p = self.params
        arg = np.einsum("nmc,nc->nm", p.friction_map_k[idx], uv_um) + p.friction_map_phase[idx]
        unit = np.sqrt(2.0 / arg.shape[1]) * np.cos(arg).sum(axis=1)
        return 1 + self.realism.friction_map_sigma * unit

    def cycle(self, data, active: np.ndarray, amp_um: np.ndarray) -> np.ndarray:
        """Set this cycle's friction of the driven spines ``active`` [N] and return the
        amplitudes [N] with the piezo's jitter."""
        r = self.realism
        idx = np.nonzero(active)[0]
        out = np.array(amp_um, float)
        if idx.size == 0:
            return out
        z = np.array([self.rngs[i].standard_normal(2) for i in idx])  # friction, amplitude
        f = 1 + r.friction_cycle_sigma * z[:, 0]
        mapped = self.has_map[idx]
        if r.friction_map_sigma > 0 and mapped.any():
            f[mapped] *= self.friction_map(idx[mapped], self.contact_point_um(data, idx[mapped]))
        mu = self.params.friction[idx] * np.clip(f, 0.2, None)
        self.model.pair_friction[self.pair[idx], 0] = mu
        self.model.pair_friction[self.pair[idx], 1] = mu
        out[idx] *= np.clip(1 + r.amplitude_jitter_sigma * z[:, 1], 0.0, None)
        return out

    def gain_factor(self, idx: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """The drift of the gains of spines ``idx`` in drive ``direction``."""
        return np.exp(self.log_gain_drift[idx, direction])

    def wait(self, duration_s: float) -> None:
        """``duration_s`` of instrument time: each direction's log gain walks randomly by
        ``gain_drift_per_sqrt_hour`` times the square root of the hours."""
        if duration_s > 0:
            step = self.realism.gain_drift_per_sqrt_hour * np.sqrt(duration_s / 3600.0)
            nd = self.log_gain_drift.shape[1]
            self.log_gain_drift += step * np.array([g.standard_normal(nd) for g in self.rngs])
