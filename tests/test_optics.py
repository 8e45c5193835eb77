"""Optics losses: closed forms, Monte Carlo rays, presets and bad input."""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from allocator import InputError
from echidna_sim.design import load_optics_preset, optics_preset_names
from echidna_sim.optics.aperture import aperture_throughput, moffat_alpha, moffat_offset_enclosed
from echidna_sim.optics.frd import frd_throughput, ring_fraction_within
from echidna_sim.optics.mc import mc_aperture_throughput, mc_frd_throughput
from echidna_sim.optics.model import OpticsModel, cubic_tilt_nodes, sn_factor
from echidna_sim.optics.tilt_stats import CUBIC, cubic_fit

DESI = load_optics_preset("desi")
FOURMOST = load_optics_preset("4most")


# -- an independent closed form: the overlap of the two cones -----------------------------------


def disc_ellipse_overlap(radius, cx, a, b):
    """Area of {x^2 + y^2 < R^2} n {(x - cx)^2 / a^2 + y^2 / b^2 < 1} by Green's theorem.

    The boundaries meet where a quadratic in x has roots (both curves are symmetric in y); the
    intersection's boundary is made of the circle's arcs inside the ellipse and the ellipse's arcs
    inside the circle, each integrated in closed form.
    """
    qa = 1 / a**2 - 1 / b**2
    qb = -2 * cx / a**2
    qc = cx**2 / a**2 + radius**2 / b**2 - 1
    if abs(qa) > 1e-15:
        xs = np.roots([qa, qb, qc])
    else:  # two circles: one root, or none when concentric
        xs = np.array([-qc / qb]) if abs(qb) > 1e-15 else np.zeros(0)
    pts = []
    for x in xs:
        if abs(x.imag) < 1e-12 and abs(x.real) <= radius:
            y = math.sqrt(max(radius**2 - x.real**2, 0.0))
            pts += [(x.real, y), (x.real, -y)]

    def in_ellipse(x, y):
        return (x - cx) ** 2 / a**2 + y**2 / b**2 < 1

    def in_circle(x, y):
        return x * x + y * y < radius**2

    if not pts:  # one inside the other, or apart
        if (radius - cx) ** 2 / a**2 <= 1 + 1e-12:  # the circle's rim on or inside the ellipse
            return math.pi * radius**2
        return math.pi * a * b if in_circle(cx + a, 0.0) else 0.0
    ts = sorted({math.atan2(y, x) % (2 * math.pi) for x, y in pts})
    ss = sorted({math.atan2(y / b, (x - cx) / a) % (2 * math.pi) for x, y in pts})
    area = 0.0
    for k in range(len(ts)):
        t0, t1 = ts[k], ts[(k + 1) % len(ts)] + (2 * math.pi if k == len(ts) - 1 else 0)
        tm = 0.5 * (t0 + t1)
        if in_ellipse(radius * math.cos(tm), radius * math.sin(tm)):
            area += 0.5 * radius**2 * (t1 - t0)
    for k in range(len(ss)):
        s0, s1 = ss[k], ss[(k + 1) % len(ss)] + (2 * math.pi if k == len(ss) - 1 else 0)
        sm = 0.5 * (s0 + s1)
        if in_circle(cx + a * math.cos(sm), b * math.sin(sm)):
            area += 0.5 * (a * b * (s1 - s0) + cx * b * (math.sin(s1) - math.sin(s0)))
    return area


def cone_overlap(theta, focal_ratio, collimator_focal_ratio):
    """Fraction of an f/N cone (uniform in sine space) inside an f/Nc cone tilted by theta.

    In direction-cosine space about the chief ray the beam is the disc of radius NA and the
    acceptance cap projects to an ellipse centred at sin(theta) cos(beta), semi-axes
    sin(beta) cos(theta) (along the tilt) and sin(beta).
    """
    na = 1 / (2 * focal_ratio)
    sb = 1 / (2 * collimator_focal_ratio)
    cb = math.sqrt(1 - sb * sb)
    area = disc_ellipse_overlap(na, math.sin(theta) * cb, sb * math.cos(theta), sb)
    return area / (math.pi * na * na)


def test_the_closed_form_overlap_is_right_in_easy_cases():
    assert disc_ellipse_overlap(1.0, 0.0, 2.0, 2.0) == pytest.approx(math.pi)
    assert disc_ellipse_overlap(1.0, 5.0, 1.0, 1.0) == 0.0
    # two unit circles a distance 1 apart: the lens 2 acos(1/2) - sqrt(3)/2
    lens = 2 * math.acos(0.5) - 0.5 * math.sqrt(3)
    assert disc_ellipse_overlap(1.0, 1.0, 1.0, 1.0) == pytest.approx(lens, rel=1e-12)


@pytest.mark.parametrize("nc", [3.57, 3.86, 4.5])
@pytest.mark.parametrize("tilt_deg", [0.0, 0.3, 1.0, 1.38, 2.38, 5.0])
def test_frd_without_intrinsic_frd_or_obstruction_is_the_overlap_of_two_cones(tilt_deg, nc):
    th = math.radians(tilt_deg)
    got = float(frd_throughput(th, 3.86, 0.0, nc, 0.0))
    assert got == pytest.approx(cone_overlap(th, 3.86, nc), abs=2e-9)


def test_zero_tilt_loses_only_the_untilted_beams_own_mismatch():
    # acceptance wider than the beam: nothing lost
    assert float(frd_throughput(0.0, 3.86, 0.474, 3.57, 0.0)) == pytest.approx(1.0, abs=1e-12)
    # acceptance narrower: exactly the annulus of sine space outside it
    na, sb, eps = 1 / 7.72, 1 / 9.0, 0.3
    want = (sb**2 - (eps * na) ** 2) / (na**2 - (eps * na) ** 2)
    assert float(frd_throughput(0.0, 3.86, eps, 4.5, 0.0)) == pytest.approx(want, abs=1e-12)
    # with intrinsic FRD, the Rice probability averaged over the annulus (scipy quad, not ours)
    sigma, beta = math.radians(0.5), math.asin(1 / 7.14)

    def integrand(s):
        return stats.rice.cdf(beta / sigma, math.asin(s) / sigma) * 2 * s

    lo, hi = 0.474 * na, na
    want = integrate.quad(integrand, lo, hi, epsabs=1e-12)[0] / (hi * hi - lo * lo)
    assert float(frd_throughput(0.0, 3.86, 0.474, 3.57, sigma)) == pytest.approx(want, abs=1e-8)


@pytest.mark.parametrize("sigma_deg", [0.0, 0.3, 0.88])
@pytest.mark.parametrize("eps", [0.0, 0.474])
def test_frd_throughput_falls_monotonically_with_tilt(sigma_deg, eps):
    th = np.radians(np.linspace(0, 3, 31))
    t = frd_throughput(th, 3.86, eps, 3.57, math.radians(sigma_deg))
    assert np.all(np.diff(t) <= 1e-12)
    assert t[-1] < t[0] - 0.05


def test_frd_quadrature_has_converged():
    th = np.radians([0.0, 0.7, 1.38, 2.38])
    for sigma in (0.0, math.radians(0.88)):
        a = frd_throughput(th, 3.86, 0.474, 3.57, sigma, n=96)
        b = frd_throughput(th, 3.86, 0.474, 3.57, sigma, n=300)
        assert np.abs(a - b).max() < 1e-6


@pytest.mark.parametrize("tilt_deg", [0.5, 2.0, 9.0])
@pytest.mark.parametrize("nc", [3.0, 3.57, 6.0])
def test_obstructed_beam_is_the_difference_of_two_overlaps(tilt_deg, nc):
    """An annulus eps NA .. NA is the disc of NA less the disc of eps NA: with tilts beyond
    the acceptance too (9 deg)."""
    th, n, eps = math.radians(tilt_deg), 3.86, 0.474
    na, sb = 1 / (2 * n), 1 / (2 * nc)
    cb = math.sqrt(1 - sb * sb)
    ell = (math.sin(th) * cb, sb * math.cos(th), sb)
    area = disc_ellipse_overlap(na, *ell) - disc_ellipse_overlap(eps * na, *ell)
    want = area / (math.pi * na * na * (1 - eps * eps))
    assert float(frd_throughput(th, n, eps, nc, 0.0)) == pytest.approx(want, abs=2e-9)


def test_a_vanishing_frd_kernel_tends_to_the_geometric_ring():
    th = np.radians([0.0, 0.61, 1.38, 2.38])
    ring = frd_throughput(th, 3.86, 0.474, 3.57, 0.0)
    for sigma_deg in (1e-2, 1e-4, 1e-6):
        t = frd_throughput(th, 3.86, 0.474, 3.57, math.radians(sigma_deg))
        assert np.all(np.isfinite(t))
        assert np.abs(t - ring).max() < max(1e-2 * sigma_deg, 2e-7)  # blurring the kinks: O(sigma)
    # a negative tilt is the same tilt the other way
    assert frd_throughput(-0.02, 3.86, 0.474, 3.57, 0.01) == pytest.approx(
        frd_throughput(0.02, 3.86, 0.474, 3.57, 0.01), abs=1e-14
    )


def test_ring_fraction_is_the_output_angle_cdf():
    # the output ring of a beam tilted by theta spans |theta - u| .. theta + u
    na, th = 1 / 7.72, math.radians(1.0)
    umax = math.asin(na)
    assert float(ring_fraction_within(th, umax + th + 1e-9, na)[0]) == pytest.approx(1.0)
    assert float(ring_fraction_within(th, 1e-6, na, 0.5)[0]) == pytest.approx(0.0)


@pytest.mark.parametrize("preset", [DESI, FOURMOST], ids=["desi", "4most"])
@pytest.mark.parametrize("tilt_deg", [0.0, 1.38, 2.3])
def test_frd_agrees_with_monte_carlo_rays_within_half_a_percent(preset, tilt_deg):
    th = math.radians(tilt_deg)
    rng = np.random.default_rng(11)
    p = preset
    got = float(
        frd_throughput(th, p.focal_ratio, p.obstruction, p.collimator_focal_ratio, p.frd_sigma_rad)
    )
    mc, err = mc_frd_throughput(
        th, p.focal_ratio, p.obstruction, p.collimator_focal_ratio, p.frd_sigma_rad, 400_000, rng
    )
    assert abs(got - mc) < max(5 * err, 1e-4)
    assert abs(got - mc) / mc < 0.005


@pytest.mark.parametrize("preset", [DESI, FOURMOST], ids=["desi", "4most"])
@pytest.mark.parametrize("defocus_um,offset_um", [(0, 0), (72, 0), (216, 0), (50, 15)])
def test_aperture_agrees_with_monte_carlo_rays_within_half_a_percent(preset, defocus_um, offset_um):
    p = preset
    kw = dict(
        focal_ratio=p.focal_ratio,
        obstruction=p.obstruction,
        core_diameter_um=p.core_diameter_um,
        seeing_fwhm_um=p.seeing_fwhm_um,
        moffat_beta=p.moffat_beta,
        offset_um=offset_um,
    )
    got = float(aperture_throughput(defocus_um, **kw))
    mc, err = mc_aperture_throughput(defocus_um, n_rays=400_000, rng=np.random.default_rng(5), **kw)
    assert abs(got - mc) < max(5 * err, 1e-4)
    assert abs(got - mc) / mc < 0.005


def test_aperture_closed_forms_and_monotonicity():
    alpha, beta, a = moffat_alpha(77.0, 3.5), 3.5, 53.5
    # centred: the Moffat's closed-form enclosed fraction
    want = 1 - (1 + (a / alpha) ** 2) ** (1 - beta)
    assert float(moffat_offset_enclosed(0.0, a, alpha, beta)) == pytest.approx(want, abs=1e-12)
    # off centre: a 2-D integral of the profile over the disc (scipy dblquad, not ours)
    s = 30.0
    norm = (beta - 1) / (math.pi * alpha**2)

    def f(y, x):
        return norm * (1 + ((x - s) ** 2 + y**2) / alpha**2) ** (-beta)

    ref = integrate.dblquad(
        f, -a, a, lambda x: -math.sqrt(a * a - x * x), lambda x: math.sqrt(a * a - x * x)
    )[0]
    assert float(moffat_offset_enclosed(s, a, alpha, beta)) == pytest.approx(ref, abs=1e-7)
    kw = dict(
        focal_ratio=3.86,
        obstruction=0.474,
        core_diameter_um=107,
        seeing_fwhm_um=77.0,
        moffat_beta=3.5,
    )
    d = aperture_throughput(np.linspace(0, 400, 41), **kw)
    assert np.all(np.diff(d) < 0)
    o = aperture_throughput(20.0, offset_um=np.linspace(0, 60, 13), **kw)
    assert np.all(np.diff(o) < 0)


def test_tip_drop_is_the_sphere_about_the_pivot():
    m = OpticsModel(DESI)
    r = np.linspace(0, 10.4, 11)
    theta = m.tilt_rad(r / 10.4)
    want = 1e3 * (250 - np.sqrt(250**2 - r**2))
    assert np.allclose(m.drop_um(theta), want, rtol=1e-12, atol=1e-9)
    assert float(m.drop_um(DESI.max_tilt_rad)) == pytest.approx(216.4, abs=0.1)


def test_tables_match_direct_evaluation():
    m = OpticsModel(DESI)
    th = np.radians(np.linspace(0, 2.38, 57))
    tab = m.frd_table(DESI.max_tilt_rad)
    assert np.abs(tab(th) - m.frd(th)).max() < 1e-6
    # without the FRD kernel the curve has kinks (u = beta - theta): still within 1e-5
    th = np.radians(np.linspace(0, 2.38, 239))
    tab0 = m.frd_table(DESI.max_tilt_rad, sigma_rad=0.0)
    assert np.abs(tab0(th) - m.frd(th, sigma_rad=0.0)).max() < 1e-5
    d = np.linspace(0, 216, 43)
    ap = m.aperture_table(216.4)
    assert np.abs(ap(d) - m.aperture(d)).max() < 1e-6


def test_focus_best_and_rms_for_a_cubic_field():
    m = OpticsModel(DESI)
    t, w = cubic_tilt_nodes()
    assert np.sum(w * t * t) == pytest.approx(1 / 3, rel=1e-10)
    drop = m.drop_um(m.tilt_rad(t))
    rms = m.focus_um(drop, mode="rms", weights=w)
    theta_rms = math.sqrt(float(np.sum(w * m.tilt_rad(t) ** 2)))  # the rms tilt angle
    assert rms == pytest.approx(float(m.drop_um(theta_rms)), rel=1e-9)
    assert rms == pytest.approx(float(m.drop_um(m.tilt_rad(1 / math.sqrt(3)))), rel=2e-4)
    best = m.focus_um(drop, mode="best", weights=w)
    ap = m.aperture_table(float(drop.max()))

    def mean(z):
        return float(np.sum(w * ap(np.abs(drop - z))))

    brute = max(mean(z) for z in np.linspace(0, float(drop.max()), 4001))
    assert mean(best) >= brute - 1e-9
    assert abs(best - rms) < 20  # the two readings of 'focus for the field' are close
    assert m.focus_um(drop, mode="home", weights=w) == 0.0


def test_noise_regimes():
    assert float(sn_factor(0.81, 1.0, "sky")) == pytest.approx(0.9)
    assert float(sn_factor(0.81, 0.5, "background")) == pytest.approx(0.405)
    assert float(sn_factor(0.64, 1.0, "source")) == pytest.approx(0.8)
    with pytest.raises(InputError):
        sn_factor(1, 1, "moon")


# -- the cubic --------------------------------------------------------------------------------


def test_cubic_constants_and_fit_on_samples_drawn_from_it():
    t, w = cubic_tilt_nodes(80)
    assert np.sum(w * t) == pytest.approx(CUBIC["mean"], rel=1e-10)
    assert math.sqrt(np.sum(w * t * t)) == pytest.approx(0.57735, abs=1e-5)
    assert CUBIC["mean"] == pytest.approx(0.5333, abs=1e-4)
    assert CUBIC["median"] == pytest.approx(0.5412, abs=1e-4)
    assert CUBIC["rms_t2"] == pytest.approx(0.2357, abs=1e-4)
    q = np.random.default_rng(3).uniform(size=20000)
    sample = np.sqrt(1 - np.sqrt(1 - q))  # inverse of the CDF 2t^2 - t^4
    fit = cubic_fit(sample)
    assert abs(fit["k_fit"] - 1) < 4 * fit["k_fit_error"]
    assert fit["chi2_p_value"] > 1e-3 and fit["ks_p_value"] > 1e-3
    assert cubic_fit(np.zeros(50))["k_fit"] is None  # all untilted: no finite exponent
    uniform_area = np.sqrt(np.random.default_rng(4).uniform(size=20000))  # n(t) = 2t
    bad = cubic_fit(uniform_area)
    assert bad["ks_p_value"] < 1e-6 and abs(bad["k_fit"]) < 0.1


# -- presets and bad input -----------------------------------------------------------------


def test_presets_load_and_validate():
    assert {"desi", "4most"} <= set(optics_preset_names())
    assert DESI.focal_ratio == 3.86 and FOURMOST.core_diameter_um == 85.0
    assert DESI.max_tilt_rad == pytest.approx(math.asin(10.4 / 250))


def _write(tmp_path, text):
    with open(load_optics_preset("desi").source) as fh:
        base = fh.read()
    f = tmp_path / "o.toml"
    f.write_text(text(base))
    return f


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda s: s.replace("focal_ratio = 3.86", "focal_ratio = -3.86"), "focal_ratio"),
        (lambda s: s.replace("obstruction = 0.474", "obstruction = 1.0"), "obstruction"),
        (lambda s: s.replace("moffat_beta = 3.5", "moffat_beta = 0.9"), "moffat_beta"),
        (lambda s: s.replace("[optics.seeing]", "[optics.seeing]\nairmass = 1.2"), "airmass"),
        (lambda s: s.replace('mode = "best"', 'mode = "auto"'), "focus.mode"),
        (lambda s: s.replace("core_diameter_um = 107.0", ""), "core_diameter_um"),
        (lambda s: s + "\n[[broken", "malformed"),
    ],
)
def test_bad_presets_name_the_key(tmp_path, edit, message):
    f = _write(tmp_path, edit)
    with pytest.raises(InputError, match=message):
        load_optics_preset(f)
