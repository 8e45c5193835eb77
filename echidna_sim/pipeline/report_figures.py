"""The report's figures, each drawn from a run's verified artifacts (``artifacts``) by
matplotlib (Agg) and returned as PNG bytes: target maps, golf trajectories, envelope cones (paper
Figure 3), the collision confusion matrix and the tilt histogram with its fit."""

from __future__ import annotations

import io

import numpy as np

from allocator.envelopes import candidate_regions
from echidna_sim.optics.tilt_stats import cubic_pdf

__all__ = [
    "target_maps",
    "golf_trajectories",
    "envelope_cones",
    "confusion_matrix",
    "tilt_histogram",
]


def _figure(nrows=1, ncols=1, size=(6.0, 5.0)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(nrows, ncols, figsize=size, squeeze=False)
    return plt, fig, ax


def _png(plt, fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    # no timestamps in the PNG: same run, same bytes
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def target_maps(allocation) -> bytes:
    """Allocated (left) and unallocated or not fully allocated (right) targets, by class; symbol
    size the observations made (left) or missing (right), as the paper's Figures 2, 4 and 5."""
    t = allocation.targets
    x, y = np.asarray(t["X_MM"]), np.asarray(t["Y_MM"])
    want, made = np.asarray(t["NUMOBS"]), np.asarray(t["NOBS"])
    cls = np.asarray(t["CLASS"]).astype(str)
    plt, fig, ax = _figure(1, 2, (11.0, 5.2))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, name in enumerate(sorted(set(cls))):
        sel = cls == name
        done = sel & (made > 0)
        short = sel & (made < want)
        c = colours[k % len(colours)]
        ax[0, 0].scatter(x[done], y[done], s=4 + 4 * made[done], color=c, lw=0, label=name)
        ax[0, 1].scatter(x[short], y[short], s=4 + 4 * (want - made)[short], color=c, lw=0)
    n_short = int((made < want).sum())
    ax[0, 0].set_title(f"allocated: {int((made > 0).sum())} of {len(t)} targets")
    ax[0, 1].set_title(f"unallocated or short: {n_short} targets")
    pad = 0.02 * max(np.ptp(x), np.ptp(y), 1.0)
    for a in ax[0]:
        a.set_xlim(x.min() - pad, x.max() + pad)
        a.set_ylim(y.min() - pad, y.max() + pad)
        a.set_aspect("equal")
        a.set_xlabel("x, mm")
        a.set_ylabel("y, mm")
    ax[0, 0].legend(loc="upper right", fontsize=7, markerscale=2)
    return _png(plt, fig)


def golf_trajectories(positioning, n_spines: int) -> bytes:
    """Tip paths of a few allocated spines around their targets (the golf moves), in um, each
    with an inset of the last moves and the tolerance circle."""
    d = positioning.arrays
    tolerance_um = float(positioning.report["parameters"]["golf"]["tolerance_um"])
    role = positioning.role
    picks = np.flatnonzero(role == "allocated")[:n_spines]
    cols = min(max(len(picks), 1), 3)
    rows = max(int(np.ceil(len(picks) / cols)), 1)
    plt, fig, ax = _figure(rows, cols, (3.6 * cols, 3.4 * rows))
    for k in range(rows * cols):
        a = ax.flat[k]
        if k >= len(picks):
            a.axis("off")
            continue
        i = picks[k]
        target = d["target_xy_mm"][i]
        path = (d["tip_xyz_mm"][:, i, :2] - target) * 1e3
        meas = (d["measured_xy_mm"][:, i] - target) * 1e3
        req = (d["requested_xy_mm"][:, i] - target) * 1e3
        a.plot(path[:, 0], path[:, 1], "-", lw=0.8, color="0.4", label="tip path")
        a.plot(meas[:, 0], meas[:, 1], "o", ms=3, color="tab:blue", label="measured")
        a.plot(req[:, 0], req[:, 1], "x", ms=4, color="tab:red", label="requested")
        a.plot([0], [0], "*", ms=9, color="tab:green", label="target")
        a.set_title(f"spine {int(d['spine'][i])}", fontsize=9)
        a.set_xlabel("x - target, um")
        a.set_ylabel("y - target, um")
        a.set_aspect("equal", adjustable="datalim")
        # the last iterations, to the tolerance circle, in a corner the path does not cross
        corner = (0.56 if path[0, 0] < 0 else 0.04, 0.56 if path[0, 1] > 0 else 0.06)
        z = a.inset_axes([*corner, 0.4, 0.4])
        z.plot(path[:, 0], path[:, 1], "-", lw=0.6, color="0.4")
        z.plot(meas[:, 0], meas[:, 1], "o", ms=2, color="tab:blue")
        z.plot([0], [0], "*", ms=6, color="tab:green")
        z.add_patch(plt.Circle((0, 0), tolerance_um, fill=False, ls="--", color="tab:green"))
        lim = 3.0 * tolerance_um
        z.set_xlim(-lim, lim)
        z.set_ylim(-lim, lim)
        z.set_aspect("equal")
        z.tick_params(labelsize=6)
    ax.flat[0].legend(fontsize=6)
    return _png(plt, fig)


def _hull(discs: np.ndarray, n: int = 48) -> np.ndarray:
    """Points of the convex hull of two discs (x, y, r)."""
    from scipy.spatial import ConvexHull

    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pts = np.concatenate([np.c_[x + r * np.cos(ang), y + r * np.sin(ang)] for x, y, r in discs])
    pts = pts + 1e-9 * np.random.default_rng(0).standard_normal(pts.shape)  # degenerate discs
    return pts[ConvexHull(pts).vertices]


def envelope_cones(allocation, pass_number: int, pitches: float = 3.0) -> bytes:
    """The allocator's move envelopes near the field centre, as the paper's Figure 3: the first
    (red) and second (green) parts of each move's uncertainty; same colours may not overlap."""

    summary = allocation.summary
    e = float(summary["positioner"]["move_error_fraction"])
    pitch = float(summary["positioner"]["pitch_mm"])
    homes, alloc = allocation.homes, allocation.allocation
    h = homes[homes["PASS"] == pass_number]
    a = alloc[alloc["PASS"] == pass_number]
    hx, hy = np.asarray(h["HOME_X_MM"]), np.asarray(h["HOME_Y_MM"])
    centre = np.array([0.5 * (hx.min() + hx.max()), 0.5 * (hy.min() + hy.max())])
    near = np.hypot(hx - centre[0], hy - centre[1]) <= pitches * pitch
    home_of = {int(s): (x, y) for s, x, y in zip(h["SPINE"], hx, hy, strict=True)}
    spines = set(int(s) for s in np.asarray(h["SPINE"])[near])
    rows = [r for r in a if int(r["SPINE"]) in spines]
    plt, fig, ax = _figure(1, 1, (6.0, 6.0))
    axis = ax[0, 0]
    from matplotlib.patches import Polygon

    if rows:
        home = np.array([home_of[int(r["SPINE"])] for r in rows])
        target = np.array([(float(r["X_MM"]), float(r["Y_MM"])) for r in rows])
        regions, _ = candidate_regions(home, target, e)
        for k in range(len(rows)):
            for phase, colour in ((0, "tab:red"), (1, "tab:green")):
                poly = Polygon(_hull(regions[k, phase]), closed=True, fc=colour, ec=colour,
                               alpha=0.35, lw=0.5)  # fmt: skip
                axis.add_patch(poly)
        axis.plot(target[:, 0], target[:, 1], "k.", ms=4, label="targets")
    used = {int(r["SPINE"]) for r in rows}
    idle = np.array([home_of[s] for s in sorted(spines - used)]).reshape(-1, 2)
    busy = np.array([home_of[s] for s in sorted(used)]).reshape(-1, 2)
    axis.plot(busy[:, 0], busy[:, 1], "+", color="0.3", ms=6, label="spine homes")
    axis.plot(idle[:, 0], idle[:, 1], "o", mfc="none", mec="k", ms=7, label="unused spines")
    axis.set_aspect("equal")
    axis.set_xlim(centre[0] - (pitches + 1) * pitch, centre[0] + (pitches + 1) * pitch)
    axis.set_ylim(centre[1] - (pitches + 1) * pitch, centre[1] + (pitches + 1) * pitch)
    axis.set_title(f"pass {pass_number}: move envelopes, e = {e:g}", fontsize=10)
    axis.set_xlabel("x, mm")
    axis.set_ylabel("y, mm")
    axis.legend(fontsize=7, loc="upper right")
    return _png(plt, fig)


def confusion_matrix(checks: dict[str, dict]) -> bytes:
    """Physics (FCL) against the envelopes, one 2 x 2 panel per check."""
    plt, fig, ax = _figure(1, len(checks), (4.2 * len(checks), 3.6))
    for a, (name, c) in zip(ax[0], checks.items(), strict=True):
        cm = c["confusion"]
        m = np.array(
            [
                [cm["collided_allowed_missed"], cm["collided_forbidden"]],
                [cm["safe_allowed"], cm["safe_forbidden_conservative"]],
            ]
        )
        a.imshow(np.log10(1 + m), cmap="Blues")
        for (i, j), v in np.ndenumerate(m):
            a.text(j, i, f"{v}", ha="center", va="center", fontsize=11,
                   color="tab:red" if (i, j) == (0, 0) and v else "k")  # fmt: skip
        a.set_xticks([0, 1], ["envelopes allow", "envelopes forbid"])
        a.set_yticks([0, 1], ["collided", "safe"])
        a.set_title(f"{name}: pair-moves", fontsize=10)
    return _png(plt, fig)


def tilt_histogram(losses) -> bytes:
    """Tilts over the patrol radius with the paper's cubic 4t(1 - t^2) and the fitted
    2(k + 1) t (1 - t^2)^k."""

    t = np.asarray(losses.table["TILT"], float)
    fit = losses.report["summary"]["overall"]["cubic_fit"]
    plt, fig, ax = _figure(1, 1, (6.0, 4.2))
    a = ax[0, 0]
    a.hist(np.clip(t, 0, 1), bins=20, range=(0, 1), density=True, color="0.75",
           label=f"{t.size} fibres, rms {np.sqrt(np.mean(t * t)):.3f}")  # fmt: skip
    grid = np.linspace(0, 1, 201)
    a.plot(grid, cubic_pdf(grid), "k-", label="4t(1 - t^2), rms 0.577")
    k = fit.get("k_fit")
    if k is not None:
        a.plot(grid, 2 * (k + 1) * grid * (1 - grid**2) ** k, "r--",
               label=f"fit k = {k:.2f} +- {fit['k_fit_error']:.2f}")  # fmt: skip
    a.set_xlabel("tilt t (tip offset / patrol radius)")
    a.set_ylabel("density")
    a.legend(fontsize=8)
    return _png(plt, fig)
