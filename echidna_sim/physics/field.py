"""N spines in one MuJoCo simulation, driven cycle by cycle by their stick-slip piezo seats.

The field is composed from the one-spine ``MjSpec`` (``spine_model.spine_spec``) by attaching it
once per spine with the prefix ``s{i}_``.  Spines carry no contact with each other: the only
contacts are each spine's ball-seat pair (collision checking is FCL's job, on the exported
shapes).

Driving.  All spines share one clock (as one drive electronics does): every cycle has a slow
phase (``ramp_ms``), a fast phase (``return_ms``) and a dwell.  A spine moving in tip direction
``t`` has its seat travel ``-t * a`` during the slow phase and ``+t * a`` during the fast one, so
the ball sticks, then slips, and the tip steps by about ``+t * a * length / radius``.  The seat
(piezo tube top) is a carriage on two slide joints with a large armature; at every phase boundary
its position and velocity are set to the waveform's, and between boundaries contact forces change
that velocity by under 2e-4 of itself (``max_seat_velocity_error`` measures it, every phase).
``prescribe="step"`` instead sets them before every time step (slower; the test compares the two).

Monitoring.  At the end of every slow phase and after every step of every fast phase (where the
seat's velocity jumps), each driven spine's ball-seat contact must exist and carry a normal force
within ``CONTACT_FORCE_BAND`` times its preload; otherwise the spine is flagged
``contact_loss`` or ``chatter`` with the time, and it is driven no further.  NaN or MuJoCo's
instability warnings raise ``SimulationError``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from allocator import InputError
from echidna_sim.errors import SimulationError
from echidna_sim.hardware.rough import RoughContact
from echidna_sim.physics.nonideal import SpineParams
from echidna_sim.physics.spine_model import SpinePreset, spine_spec

__all__ = [
    "FieldSim",
    "SimulationError",
    "build_field_spec",
    "interleave",
    "CONTACT_FORCE_BAND",
]

CONTACT_FORCE_BAND = (0.25, 4.0)
STUCK_TORQUE_FACTOR = 20.0  # a locked mount holds 20x the drive's friction torque
REST_CHUNK = 100  # steps between re-prescriptions of a resting seat
PHASE_TOLERANCE = 0.02  # a waveform phase may differ from its whole number of steps by 2%


def build_field_spec(
    preset: SpinePreset,
    pivots_mm: np.ndarray,
    zenith_deg: float = 0.0,
    counterweight_mass_g: np.ndarray | None = None,
):
    """``MjSpec`` of spines at ``pivots_mm`` [N, 2], gravity tilted by ``zenith_deg`` towards +x;
    ``counterweight_mass_g`` [N] gives each spine its own balance."""
    import mujoco

    world = mujoco.MjSpec()
    world.copy_during_attach = True  # the one spine spec is attached once per spine
    child = spine_spec(preset)
    world.option.timestep = child.option.timestep
    world.option.cone = child.option.cone
    world.option.impratio = child.option.impratio
    world.option.integrator = child.option.integrator
    world.option.disableflags = child.option.disableflags
    world.option.noslip_iterations = child.option.noslip_iterations
    z = np.deg2rad(zenith_deg)
    world.option.gravity = child.option.gravity = [9.81 * np.sin(z), 0.0, -9.81 * np.cos(z)]
    for i, (x, y) in enumerate(np.asarray(pivots_mm, float)):
        frame = world.worldbody.add_frame(pos=[x * 1e-3, y * 1e-3, 0.0])
        world.attach(child, prefix=f"s{i}_", frame=frame)
    if counterweight_mass_g is not None:
        for i, mass_g in enumerate(np.asarray(counterweight_mass_g, float)):
            world.geom(f"s{i}_counterweight").mass = mass_g * 1e-3
    return world


@dataclass
class MoveRecord:
    """What one call of ``FieldSim.run`` produced; times in s, positions in mm."""

    t: np.ndarray  # [K]
    tip_xyz_mm: np.ndarray  # [K, N, 3]
    cycles: np.ndarray  # [N] cycles each spine was driven
    wall_s: float
    sim_s: float
    events: list = field(default_factory=list)


def interleave(dirs: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """Per spine, the cycle-by-cycle directions for ``counts`` [N, 2] cycles of ``dirs`` [N, 2],
    spread evenly (each direction's cycles at the midpoints of equal slices of the move)."""
    out = []
    for (d1, d2), (n1, n2) in zip(np.asarray(dirs), np.asarray(counts), strict=True):
        keys = np.concatenate(
            [(np.arange(n1) + 0.5) / max(n1, 1), (np.arange(n2) + 0.5) / max(n2, 1)]
        )
        seq = np.concatenate([np.full(n1, d1), np.full(n2, d2)])
        out.append(seq[np.argsort(keys, kind="stable")])
    return out


# the seat pad at the carriage's velocity jumps: "continuous" (only its spring ties it, as in
# hardware) or "carried" (jerked with it: the error of before, kept for its study; docs/model.md)
PAD_VELOCITY = ("continuous", "carried")


class FieldSim:
    """A field of spines at ``pivots_mm`` with per-spine ``params`` (see ``nonideal.py``)."""

    def __init__(
        self,
        preset: SpinePreset,
        pivots_mm: np.ndarray,
        params: SpineParams,
        zenith_deg: float | None = None,
        islands: bool = False,
        prescribe: str = "phase",
        pad_velocity: str = "continuous",
    ):
        import mujoco

        self._mj = mujoco
        self.preset = preset
        self.pivots_mm = np.asarray(pivots_mm, float).reshape(-1, 2)
        self.n = len(self.pivots_mm)
        if params.n != self.n:
            raise ValueError("params and pivots disagree on the number of spines")
        if prescribe not in ("phase", "step") or pad_velocity not in PAD_VELOCITY:
            raise ValueError(f"prescribe must be 'phase' or 'step', pad_velocity in {PAD_VELOCITY}")
        self.params = params
        self.prescribe = prescribe
        zen = preset.nonideal.zenith_deg if zenith_deg is None else zenith_deg
        self.zenith_deg = zen
        self.realism = preset.realism.applied()
        rough = not self.realism.is_ideal
        spec = build_field_spec(preset, self.pivots_mm, zen,
                                params.counterweight_mass_g if rough else None)  # fmt: skip
        if islands:
            spec.option.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.qx = np.array([m.joint(f"s{i}_piezo_x").qposadr[0] for i in range(self.n)])
        self.qy = np.array([m.joint(f"s{i}_piezo_y").qposadr[0] for i in range(self.n)])
        self.vx = np.array([m.joint(f"s{i}_piezo_x").dofadr[0] for i in range(self.n)])
        self.vy = np.array([m.joint(f"s{i}_piezo_y").dofadr[0] for i in range(self.n)])
        self.pivot_dof = np.array([m.joint(f"s{i}_pivot").dofadr[0] for i in range(self.n)])
        self.tip = np.array([m.site(f"s{i}_tip").id for i in range(self.n)])
        self.ball_geom = np.array([m.geom(f"s{i}_ball").id for i in range(self.n)])
        self.pair = np.array([m.pair(f"s{i}_drive").id for i in range(self.n)])
        self.act = np.array([m.actuator(f"s{i}_preload").id for i in range(self.n)])
        self._geom_to_spine = np.full(m.ngeom, -1)
        self._geom_to_spine[self.ball_geom] = np.arange(self.n)
        g = preset.geometry
        self.length_mm = g.spine_length_mm
        self.radius_mm = g.ball_radius_mm
        self.patrol_mm = g.patrol_radius_mm
        m.pair_friction[self.pair, 0] = params.friction
        m.pair_friction[self.pair, 1] = params.friction
        self.data.ctrl[self.act] = params.preload_n
        torque = params.friction * params.preload_n * g.ball_radius_mm * 1e-3
        for k in range(3):
            m.dof_frictionloss[self.pivot_dof + k] = np.where(
                params.stuck, STUCK_TORQUE_FACTOR * torque, 0.0
            )
        self.rough = RoughContact(m, params, preset, self.pivot_dof) if rough else None
        continuous = pad_velocity == "continuous" and self.rough is not None  # PAD_VELOCITY
        self.pad_dofs = self.rough.pad_dofs if continuous else None
        d = self.drive = preset.drive
        dt = m.opt.timestep
        self.n_slow = max(1, round(d.ramp_ms * 1e-3 / dt))
        self.n_fast = max(1, round(d.return_ms * 1e-3 / dt))
        self.n_dwell = max(0, round(d.period_s / dt) - self.n_slow - self.n_fast)
        self.cycle_s = (self.n_slow + self.n_fast + self.n_dwell) * dt
        for label, want_s, n_steps in (
            ("ramp_ms", d.ramp_ms * 1e-3, self.n_slow),
            ("return_ms", d.return_ms * 1e-3, self.n_fast),
            ("1 / rate_hz", d.period_s, self.n_slow + self.n_fast + self.n_dwell),
        ):
            if abs(n_steps * dt - want_s) > PHASE_TOLERANCE * want_s:
                raise InputError(
                    f"spine preset {preset.name!r}: time step {dt:g} s cannot resolve "
                    f"{label} = {want_s * 1e3:g} ms (it would run {n_steps * dt * 1e3:g} ms); "
                    "use a time step that divides it"
                )
        self.halted = np.zeros(self.n, bool)  # spines stopped after a contact fault
        self.events: list[dict] = []
        self.max_seat_velocity_error = 0.0
        mujoco.mj_forward(m, self.data)
        self.step(round(5e-3 / dt))  # let the preload seat the balls
        self._check_contacts(np.ones(self.n, bool), "settle")

    def wait(self, duration_s: float) -> None:
        """Instrument time passing without drive (metrology): at a rough realism level the
        gains drift (``RoughContact.wait``)."""
        if self.rough is not None:
            self.rough.wait(duration_s)

    # -- state -------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def tips_mm(self) -> np.ndarray:
        """Tip positions [N, 3] in mm, from the current state."""
        self._mj.mj_kinematics(self.model, self.data)
        return 1e3 * self.data.site_xpos[self.tip]

    def tips_rel_mm(self) -> np.ndarray:
        """Tip offsets from home [N, 2] in mm."""
        return self.tips_mm()[:, :2] - self.pivots_mm

    def contact_normal_n(self) -> np.ndarray:
        """Normal force of each spine's ball-seat contact [N] (0 where there is none)."""
        d = self.data
        out = np.zeros(self.n)
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            spine = np.maximum(self._geom_to_spine[geoms[:, 0]], self._geom_to_spine[geoms[:, 1]])
            ok = spine >= 0
            adr = d.contact.efc_address[: d.ncon][ok]
            np.add.at(out, spine[ok], d.efc_force[adr])
        return out

    def step(self, n_steps: int) -> None:
        if n_steps <= 0:
            return
        self._mj.mj_step(self.model, self.data, n_steps)
        if not np.isfinite(self.data.qpos).all() or not np.isfinite(self.data.qvel).all():
            raise SimulationError(f"NaN in the state at t = {self.data.time:.6f} s")
        w = self.data.warning
        for kind in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL"):
            if w[int(getattr(self._mj.mjtWarning, kind))].number:
                raise SimulationError(f"MuJoCo warning {kind} at t = {self.data.time:.6f} s")

    # -- drive -------------------------------------------------------------------------------

    def seat_amplitudes_m(self, direction: np.ndarray, amplitude_um: np.ndarray) -> np.ndarray:
        """Seat displacement [N, 2] (m) of the slow phase for drive ``direction`` [N] (-1 idle).

        The tip steps along ``+t``; the seat travels ``-t * a`` in the slow phase, with ``a`` the
        commanded amplitude (a multiple of the design's, times the driver's commissioned
        ``full_drive_scale``) less the dead zone, times the gain of that direction and position.
        """
        p = self.params
        out = np.zeros((self.n, 2))
        on = (direction >= 0) & ~self.halted
        if not on.any():
            return out
        i = np.nonzero(on)[0]
        j = direction[i]
        axis, sign = j // 2, np.where(j % 2 == 0, 1.0, -1.0)
        ang = p.axis_angle_rad[i, axis]
        t = sign[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        rel = self.tips_rel_mm()[i] / self.patrol_mm
        pos_gain = np.clip(1 + np.sum(rel * p.position_gain_per_patrol[i], axis=1), 0.0, None)
        a_um = self.realism.full_drive_scale * amplitude_um[i]
        a_um = np.maximum(a_um - p.dead_zone_um[i], 0.0) * p.gain[i, j] * pos_gain
        if self.rough is not None:
            a_um = a_um * self.rough.gain_factor(i, j)
        out[i] = -t * (a_um * 1e-6)[:, None]
        return out

    def _set_seat(self, pos_m: np.ndarray, vel_ms: np.ndarray) -> None:
        d = self.data
        if self.pad_dofs is not None:  # only the pad's spring ties it to the carriage
            d.qvel[self.pad_dofs[:, 0]] -= vel_ms[:, 0] - d.qvel[self.vx]
            d.qvel[self.pad_dofs[:, 1]] -= vel_ms[:, 1] - d.qvel[self.vy]
        d.qpos[self.qx], d.qpos[self.qy] = pos_m[:, 0], pos_m[:, 1]
        d.qvel[self.vx], d.qvel[self.vy] = vel_ms[:, 0], vel_ms[:, 1]

    def _phase(self, start_m, vel_ms, n_steps, watch=None, where="") -> None:
        """Prescribe the seat from ``start_m`` at ``vel_ms`` for ``n_steps``; with ``watch`` (the
        driven spines) the contacts are checked after every step of the phase."""
        if n_steps <= 0:
            return
        if watch is not None and watch.any():
            dt = self.model.opt.timestep
            self._set_seat(start_m, vel_ms)
            for k in range(n_steps):
                if self.prescribe == "step":
                    self._set_seat(start_m + vel_ms * (k * dt), vel_ms)
                self.step(1)
                self._check_contacts(watch, where)
            self._track_seat_velocity(vel_ms)
            return
        if self.prescribe == "step":
            dt = self.model.opt.timestep
            for k in range(n_steps):
                self._set_seat(start_m + vel_ms * (k * dt), vel_ms)
                self.step(1)
            return
        self._set_seat(start_m, vel_ms)
        self.step(n_steps)
        self._track_seat_velocity(vel_ms)

    def _track_seat_velocity(self, vel_ms) -> None:
        """Largest relative drift of the seats' velocity from the prescribed one, so far."""
        d = self.data
        v = np.stack([d.qvel[self.vx], d.qvel[self.vy]], axis=1)
        scale = np.abs(vel_ms).max()
        if scale > 0:
            err = float(np.abs(v - vel_ms).max() / scale)
            self.max_seat_velocity_error = max(self.max_seat_velocity_error, err)

    def cycle(self, seat_m: np.ndarray, reverse: bool = False) -> None:
        """One sawtooth cycle with slow-phase seat travel ``seat_m`` [N, 2] (m).

        ``reverse`` plays the waveform backwards in time (fast phase first), as ``stepsize
        --reverse`` asks; the drive's own - directions use mirrored seat travel instead.
        """
        dt = self.model.opt.timestep
        slow_v = seat_m / (self.n_slow * dt)
        fast_v = -seat_m / (self.n_fast * dt)
        zero = np.zeros_like(seat_m)
        active = np.any(seat_m != 0, axis=1)
        if not reverse:
            self._phase(zero, slow_v, self.n_slow)
            self._check_contacts(active, "ramp")
            self._phase(seat_m, fast_v, self.n_fast, watch=active, where="return")
        else:
            self._phase(zero, -fast_v, self.n_fast, watch=active, where="return")
            self._phase(seat_m, -slow_v, self.n_slow)
            self._check_contacts(active, "ramp")
        self._phase(zero, zero, self.n_dwell)

    def _check_contacts(self, active: np.ndarray, where: str) -> None:
        if not active.any():
            return
        fn = self.contact_normal_n()
        lo, hi = CONTACT_FORCE_BAND
        pre = self.params.preload_n
        lost = active & ~self.halted & (fn <= 0)
        bad = active & ~self.halted & ~lost & ((fn < lo * pre) | (fn > hi * pre))
        for kind, mask in (("contact_loss", lost), ("chatter", bad)):
            for i in np.nonzero(mask)[0]:
                self.events.append(
                    {
                        "spine": int(i),
                        "kind": kind,
                        "t_s": self.time_s,
                        "phase": where,
                        "normal_n": float(fn[i]),
                        "preload_n": float(pre[i]),
                    }
                )
                self.halted[i] = True

    def run(
        self,
        schedules: list[np.ndarray],
        amplitude_um: np.ndarray | float | None = None,
        record_every: int = 4,
        reverse: bool = False,
        progress=None,
    ) -> MoveRecord:
        """Drive spine i through ``schedules[i]`` (one direction index per cycle, -1 = rest).

        Returns tip positions every ``record_every`` cycles (and at the start and the end).
        """
        if len(schedules) != self.n:
            raise ValueError("one schedule per spine is needed")
        amp = np.broadcast_to(
            np.asarray(self.drive.amplitude_um if amplitude_um is None else amplitude_um, float),
            (self.n,),
        ).copy()
        n_cycles = max((len(s) for s in schedules), default=0)
        table = np.full((n_cycles, self.n), -1, int)
        for i, s in enumerate(schedules):
            table[: len(s), i] = s
        t0_wall, t0_sim = time.perf_counter(), self.time_s
        ts, tips = [self.time_s], [self.tips_mm()]
        n_events = len(self.events)
        for c in range(n_cycles):
            amp_c = amp if self.rough is None else self.rough.cycle(self.data, table[c] >= 0, amp)
            self.cycle(self.seat_amplitudes_m(table[c], amp_c), reverse=reverse)
            if (c + 1) % record_every == 0 or c == n_cycles - 1:
                ts.append(self.time_s)
                tips.append(self.tips_mm())
            if progress is not None:
                progress.update(1)
        cycles = np.array([len(s) for s in schedules])
        return MoveRecord(
            t=np.array(ts),
            tip_xyz_mm=np.array(tips),
            cycles=cycles,
            wall_s=time.perf_counter() - t0_wall,
            sim_s=self.time_s - t0_sim,
            events=self.events[n_events:],
        )

    def move(self, dirs: np.ndarray, counts: np.ndarray, record_every: int = 4) -> MoveRecord:
        """Each spine runs ``counts[i]`` cycles in directions ``dirs[i]`` (two each), interleaved
        evenly so that its tip travels close to the straight line between its ends."""
        return self.run(interleave(dirs, counts), record_every=record_every)

    def rest(self, duration_s: float) -> MoveRecord:
        """Let every spine stand for ``duration_s`` (drive off); returns start and end tips."""
        t0_wall, t0_sim = time.perf_counter(), self.time_s
        start = self.tips_mm()
        zero = np.zeros((self.n, 2))
        left = round(duration_s / self.model.opt.timestep)
        while left > 0:  # the piezo holds the seat: prescribe it again every REST_CHUNK steps
            chunk = min(left, REST_CHUNK)
            self._set_seat(zero, zero)
            self.step(chunk)
            left -= chunk
        return MoveRecord(
            t=np.array([t0_sim, self.time_s]),
            tip_xyz_mm=np.array([start, self.tips_mm()]),
            cycles=np.zeros(self.n, int),
            wall_s=time.perf_counter() - t0_wall,
            sim_s=self.time_s - t0_sim,
        )
