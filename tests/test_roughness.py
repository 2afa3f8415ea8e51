"""Road profiles (docs/how-to/recorded-data.md): ISO 8608 fit and class, IRI (ASTM E1926), and ``ridelab road``."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.errors import ScenarioError
from ridelab.roads.profiles import RoadProfile
from ridelab.roads.roughness import IRI_BASE_M, golden_car_gain, iri, iso8608_fit, iso_class_of, sine_iri

runner = CliRunner()


def power_law_profile(gd_n0: float, w: float, length: float, dx: float, rng: np.random.Generator) -> RoadProfile:
    """A Gaussian profile of one-sided PSD ``gd_n0 (n/0.1)^-w`` (written here, independent of ridelab's generators):
    one cosine per bin of a grid twice the record's length, amplitude ``sqrt(2 G(n_k) dn)``, uniform phase."""
    n_pts = round(length / dx)
    m = 2 * n_pts
    n = np.fft.rfftfreq(m, dx)
    G = np.zeros_like(n)
    G[1:] = gd_n0 * (n[1:] / 0.1) ** (-w)
    c = 0.5 * m * np.sqrt(2.0 * G * n[1]) * np.exp(1j * rng.uniform(0.0, 2.0 * np.pi, n.size))
    return RoadProfile(distance=np.arange(n_pts) * dx, height=np.fft.irfft(c, n=m)[:n_pts])


def _write(path: Path, profile: RoadProfile, right: RoadProfile | None = None, std: bool = False) -> Path:
    cols = ["distance_m", "height_m"] + (["height_std_m"] if std else []) + (["height_right_m"] if right else [])
    data = [profile.distance, profile.height] + ([np.full(profile.distance.size, 1e-3)] if std else [])
    data += [right.height] if right else []
    rows = np.column_stack(data)
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in rows) + "\n")
    return path


# --- closed forms ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("wavelength", [2.0, 5.0, 10.0, 30.0])
def test_iri_of_a_long_sine_is_its_closed_form(wavelength: float) -> None:
    # docs/how-to/recorded-data.md: IRI = 1000 (2/pi) |H(2 pi V / lambda)| 2 pi A / lambda sinc(0.25 / lambda) for a long sine
    dx, A = 0.05, 0.004
    x = np.arange(0.0, 4000.0, dx)
    r = iri(RoadProfile(distance=x, height=A * np.sin(2 * np.pi * x / wavelength)))
    assert r.iri_m_per_km == pytest.approx(sine_iri(A, wavelength, dx), rel=5e-3)


def test_iri_of_a_plane_is_zero_and_scales_with_the_profile() -> None:
    # a constant grade: the 11 m initialisation starts the car in its steady state on the slope, nothing moves
    x = np.arange(0.0, 300.0, 0.1)
    assert iri(RoadProfile(distance=x, height=0.03 * x)).iri_m_per_km == pytest.approx(0.0, abs=1e-9)
    # linear in the profile: twice the heights, twice the IRI; adding a grade changes nothing
    rng = np.random.default_rng(4)
    p = power_law_profile(64e-6, 2.0, 300.0, 0.1, rng)
    base = iri(p).iri_m_per_km
    assert iri(RoadProfile(distance=p.distance, height=2 * p.height)).iri_m_per_km == pytest.approx(2 * base, rel=1e-9)
    graded = RoadProfile(distance=p.distance, height=p.height + 0.02 * p.distance)
    assert iri(graded).iri_m_per_km == pytest.approx(base, rel=1e-9)


def test_golden_car_is_most_sensitive_at_the_published_wavelengths() -> None:
    # Sayers & Karamihas, "The Little Book of Profiling" (UMTRI, 1998), ch. "The IRI": the IRI responds most to
    # wavelengths of about 2.4 m and 15.4 m (the golden car's wheel hop and body bounce at 80 km/h), read off its
    # gain plot; here with the 250 mm moving average
    lam = np.geomspace(1.0, 50.0, 4000)
    g = golden_car_gain(lam) * np.abs(np.sinc(IRI_BASE_M / lam))
    peaks = lam[1:-1][(g[1:-1] > g[:-2]) & (g[1:-1] > g[2:])]
    assert peaks.size == 2
    assert peaks[0] == pytest.approx(2.4, rel=0.06)
    assert peaks[1] == pytest.approx(15.4, rel=0.06)


def test_segments_partition_the_profile_and_average_to_the_whole() -> None:
    p = power_law_profile(256e-6, 2.0, 1050.0, 0.25, np.random.default_rng(2))
    r = iri(p, segment_m=100.0)
    assert [s.start_m for s in r.segments] == pytest.approx(np.arange(11) * 100.0)
    assert r.segments[-1].end_m == pytest.approx(r.distance[-1])
    counts = np.array([np.sum((r.distance > s.start_m) & (r.distance <= s.end_m + 1e-9)) for s in r.segments])
    assert counts.sum() == r.rectified.size
    mean = np.dot(counts, [s.iri_m_per_km for s in r.segments]) / counts.sum()
    assert mean == pytest.approx(r.iri_m_per_km, rel=1e-9)


def test_iso_classes_by_their_bounds() -> None:
    # docs/explanation/method.md#road: A < 32e-6 <= B ... the geometric means inside, a bound belongs to the lower class
    assert [iso_class_of(g) for g in (16e-6, 64e-6, 256e-6, 1024e-6, 4096e-6, 16384e-6, 65536e-6, 262144e-6)] == list("ABCDEFGH")
    assert iso_class_of(8192e-6) == "E"
    assert iso_class_of(8192e-6 * (1 + 1e-9)) == "F"


# --- statistics --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("w", [2.0, 2.5])
def test_iso8608_fit_of_power_law_profiles(w: float) -> None:
    # 2 km at 50 mm: over 20 profiles the fit's spread is ~5 % in Gd(n0) and ~0.025 in w (measured); the bounds
    # (20 %, 0.15) are 4-6 of those on every profile
    for seed in range(5):
        f = iso8608_fit(power_law_profile(256e-6, w, 2000.0, 0.05, np.random.default_rng(seed)))
        assert f.gd_n0_m3 == pytest.approx(256e-6, rel=0.20)
        assert f.waviness == pytest.approx(w, abs=0.15)
        assert f.iso_class == "C"
        assert f.band == pytest.approx((2**-6.5, 2**1.5))


def test_iso8608_band_follows_what_the_record_supports() -> None:
    # 200 m at 0.2 m: the Welch segments are 25.6 m (4 bins: 0.156 cycles/m) and half Nyquist 1.25 cycles/m
    f = iso8608_fit(power_law_profile(1024e-6, 2.0, 200.0, 0.2, np.random.default_rng(1)))
    assert f.band[0] >= 4 / 25.6 * 0.999
    assert f.band[1] <= 1.25 * 1.001
    assert f.centres.size >= 3


# --- bad input ---------------------------------------------------------------------------------------------------


def test_short_profiles_are_refused() -> None:
    x = np.arange(0.0, 500.0, 0.1)
    short = np.arange(0.0, 10.0, 0.1)
    with pytest.raises(ScenarioError, match="long and fine enough"):
        iso8608_fit(RoadProfile(distance=short, height=np.sin(short)), "p.csv")
    with pytest.raises(ScenarioError, match=r"at least 11\.25 m"):
        iri(RoadProfile(distance=short, height=np.sin(short)), name="p.csv")
    with pytest.raises(ScenarioError, match="--segment"):
        iri(RoadProfile(distance=x, height=np.zeros_like(x)), segment_m=0.0)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("", "the file is empty"),
        ("distance,height\n", "no line of numbers"),
        ("distance_m,height_m\n" + "".join(f"{0.1 * i:.1f},{5 * np.sin(i):.3f}\n" for i in range(3000)),
         "give the units with --units"),  # (heights in mm)
        ("distance_m,height_m\n" + "".join(f"{0.1 * i:.1f},0\n" for i in range(60)), "long and fine enough"),
    ],
)  # fmt: skip
def test_road_command_bad_input_is_one_line(tmp_path: Path, content: str, needle: str) -> None:
    f = tmp_path / "p.csv"
    f.write_text(content)
    res = runner.invoke(app, ["road", str(f), "--out", str(tmp_path / "out"), "--no-figures"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ridelab: error:") and needle in lines[0], res.stderr
    assert str(f) in lines[0]
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_road_command_binary_file_is_one_line(tmp_path: Path) -> None:
    f = tmp_path / "p.csv"
    f.write_bytes(b"distance_m,height_m\n0,0\n\x89PNG\r\n\x1a\n\xd0\xff\x00")
    res = runner.invoke(app, ["road", str(f), "--out", str(tmp_path / "out"), "--no-figures"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ridelab: error: road.profile") and "a binary file" in lines[0]
    assert not (tmp_path / "out").exists()


def test_road_command_missing_file(tmp_path: Path) -> None:
    res = runner.invoke(app, ["road", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "an existing profile file" in res.stderr


# --- the command -------------------------------------------------------------------------------------------------


def test_road_command_writes_spec_12(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    left = power_law_profile(1024e-6, 2.0, 600.0, 0.1, rng)
    right = power_law_profile(4096e-6, 2.0, 600.0, 0.1, rng)
    f = _write(tmp_path / "road_profile.csv", left, right, std=True)  # an estimate's file: the std column read past
    out = tmp_path / "out"
    res = runner.invoke(app, ["road", str(f), "--out", str(out), "--segment", "50"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "road.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    conforms(doc, "road")
    assert doc["length_m"] == pytest.approx(599.9) and doc["spacing_m"] == pytest.approx(0.1)
    assert set(doc["iso8608"]) >= {"gd_n0_m3", "waviness", "band_cycles_per_m", "iso_class"}
    assert len(doc["iri_segments"]) == 12
    assert set(doc["iri_segments"][0]) == {"start_m", "end_m", "iri_m_per_km"}
    assert doc["iri_m_per_km"] == pytest.approx(iri(left, 50.0).iri_m_per_km)
    # the right track has 4x the PSD: twice the IRI (IRI is linear in the heights), 4x the fitted Gd(n0)
    assert doc["right"]["iri_m_per_km"] / doc["iri_m_per_km"] == pytest.approx(2.0, rel=0.2)
    assert doc["right"]["iso8608"]["gd_n0_m3"] / doc["iso8608"]["gd_n0_m3"] == pytest.approx(4.0, rel=0.4)
    assert (out / "fig_road_psd.png").stat().st_size > 10_000 and (out / "fig_iri.png").stat().st_size > 10_000
    assert "ISO 8608 class" in res.stdout and "IRI" in res.stdout


def test_road_command_reads_opencrg(tmp_path: Path) -> None:
    pycrg = pytest.importorskip("pycrg")
    u = np.arange(0.0, 400.0, 0.1)
    z = 0.004 * np.sin(2 * np.pi * u / 10.0)
    pycrg.write(str(tmp_path / "t.crg"), z[:, None] * np.ones(3), 0.1, [-1.0, 0.0, 1.0])
    out = tmp_path / "o"
    res = runner.invoke(app, ["road", str(tmp_path / "t.crg"), "--out", str(out), "--no-figures"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "road.json").read_text())
    conforms(doc, "road")
    assert doc["iri_m_per_km"] == pytest.approx(sine_iri(0.004, 10.0, 0.1), rel=0.02)  # (400 m: the start's share)


# --- [road] waviness (docs/how-to/recorded-data.md) ------------------------------------------------------------------------


def test_waviness_model_psd_integrates_to_its_variance() -> None:
    from scipy.integrate import quad

    from ridelab.roads.profiles import _band_power
    from ridelab.roads.spec import RoadSpec

    for w in (1.5, 2.5, 3.0):
        spec = RoadSpec(gq_n0=256e-6, cutoff=0.01, waviness=w)
        numeric = quad(lambda n, s=spec: float(s.model_psd(np.array(n))), 0.0, np.inf, limit=400)[0]
        assert spec.variance == pytest.approx(numeric, rel=1e-7)
        edges = np.array([0.0, 0.003, 0.05, 1.0])
        parts = _band_power(spec, edges[:-1], edges[1:])
        for (a, b), p in zip(itertools.pairwise(edges), parts, strict=True):
            assert p == pytest.approx(quad(lambda n, s=spec: float(s.model_psd(np.array(n))), a, b)[0], rel=1e-7)
    # the general formula is continuous into the closed form of w = 2 (arctan; pi Gq n0^2 / (2 nq))
    near = RoadSpec(gq_n0=256e-6, waviness=2.0 + 1e-9)
    assert near.variance == pytest.approx(RoadSpec(gq_n0=256e-6).variance, rel=1e-7)


@pytest.mark.parametrize("generator", ["harmonic", "fft"])
def test_generators_draw_the_waviness_iso8608_fits(generator: str) -> None:
    from ridelab.roads.profiles import PROFILE_GENERATORS
    from ridelab.roads.spec import RoadSpec

    spec = RoadSpec(gq_n0=1024e-6, cutoff=0.001, waviness=2.5)  # (cut-off far below the ISO band: a clean power law)
    x = np.arange(0.0, 2000.0, 0.05)
    fit = iso8608_fit(PROFILE_GENERATORS[generator](spec, x, np.random.default_rng(11)))
    assert fit.waviness == pytest.approx(2.5, abs=0.15)
    assert fit.gd_n0_m3 == pytest.approx(1024e-6, rel=0.2)


def test_waviness_belongs_to_the_harmonic_and_fft_generators() -> None:
    from ridelab.scenario.files import parse_scenario

    with pytest.raises(ScenarioError, match=r"road\.waviness = 2\.5.*generator = \"harmonic\" or \"fft\""):
        parse_scenario({"road": {"waviness": 2.5}})
    with pytest.raises(ScenarioError, match=r"road\.waviness.*belongs to the random road"):
        parse_scenario({"road": {"kind": "bump", "height": 0.05, "length": 1.0, "waviness": 2.5},
                        "plant": {"road_input": "held"}})  # fmt: skip
    with pytest.raises(ScenarioError, match=r"road\.waviness"):
        parse_scenario({"road": {"generator": "fft", "waviness": 0.8}, "plant": {"road_input": "held"}})
    sc = parse_scenario({"road": {"generator": "fft", "waviness": 2.5}, "plant": {"road_input": "held"}})
    assert sc.road.spec().waviness == 2.5 and not sc.road.exact


def test_a_road_of_other_waviness_is_simulated_without_exact_statistics() -> None:
    from ridelab.pipeline import run
    from ridelab.scenario.files import parse_scenario

    sc = parse_scenario({"road": {"generator": "fft", "waviness": 2.5}, "plant": {"road_input": "held"},
                         "simulation": {"duration": 3.0, "discard": 0.5, "controllers": ["passive", "lqr"]},
                         "validation": {"enabled": False}})  # fmt: skip
    m = run(sc).metrics
    assert m["exact_statistics"].startswith("not applicable: road.waviness = 2.5")
    assert m["controllers"]["lqr"]["rms_exact"] is None
    assert m["controllers"]["lqr"]["rms"]["body_acc"] > 0.0
