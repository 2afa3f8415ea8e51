"""Profiles as profilers export them: headerless text, other separators and names, units, grade and altitude,
uneven spacing (docs/how-to/measured-road.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ridelab.cli import app
from ridelab.errors import ScenarioError
from ridelab.roads.profiles import RoadProfile
from ridelab.roads.roughness import IRI_BASE_M, IRI_INIT_M, IRI_SPEED, golden_car, iri, iso8608_fit, sine_iri
from ridelab.roads.text_profiles import read_profile_text

runner = CliRunner()


def _road(n: int = 4000, dx: float = 0.25, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A rough road (random walk of slopes, ~class C), heights about 0 [m]."""
    rng = np.random.default_rng(seed)
    x = dx * np.arange(n)
    h = np.cumsum(np.cumsum(rng.standard_normal(n)) * 1e-4)
    return x, h - h.mean()


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --- formats ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fmt", "sep"),
    [("{:.4f} {:.9f}", "whitespace"), ("{:.4f},{:.9f}", "comma"), ("{:.4f}\t{:.9f}", "tab"),
     ("{:.4f};{:.9f}", "semicolon")],
)  # fmt: skip
def test_headerless_text_in_every_separator_reads_the_same(tmp_path: Path, fmt: str, sep: str) -> None:
    x, h = _road(200)
    text = "\n".join(fmt.format(a, b) for a, b in zip(x, h, strict=True))
    left, right = read_profile_text(_write(tmp_path, f"{sep}.txt", text))
    assert right is None
    assert np.allclose(left.distance, x, atol=1e-12) and np.allclose(left.height, h, atol=1e-9)


def test_semicolons_with_decimal_commas(tmp_path: Path) -> None:
    # 0,25;583,125 is 0.25 m, 583.125 m (the European spreadsheet export)
    text = "Station;Elevation\n0,00;583,100\n0,25;583,125\n0,50;583,150\n"
    left, _ = read_profile_text(_write(tmp_path, "eu.csv", text))
    assert np.allclose(left.distance, [0.0, 0.25, 0.5]) and np.allclose(left.height, [583.1, 583.125, 583.15])


def test_columns_by_name_and_number_and_units(tmp_path: Path) -> None:
    x, h = _road(300)
    rows = "\n".join(f"{i},{a / 0.3048:.6f},{1000 * b:.6f},{-1000 * b:.6f},7" for i, (a, b) in
                     enumerate(zip(x, h, strict=True)))  # fmt: skip
    p = _write(tmp_path, "export.csv", "# profiler export\nn,dist,left,right,flag\n" + rows)
    with pytest.raises(ScenarioError, match="--columns"):  # five columns: which?
        read_profile_text(p)
    by_name = read_profile_text(p, ("dist", "left", "right"), ("ft", "mm"))
    by_number = read_profile_text(p, ("2", "3", "4"), ("ft", "mm"))
    for left, right in (by_name, by_number):
        assert right is not None
        assert np.allclose(left.distance, x, atol=1e-6) and np.allclose(left.height, h, atol=1e-9)
        assert np.allclose(right.height, -h, atol=1e-9)
    with pytest.raises(ScenarioError, match=r"names: n, dist, left, right, flag"):
        read_profile_text(p, ("dist", "elevation"))
    with pytest.raises(ScenarioError, match=r"1\.\.5"):
        read_profile_text(p, ("2", "9"))
    with pytest.raises(ScenarioError, match="--units"):
        read_profile_text(p, ("2", "3"), ("furlong",))


def test_a_windows_export_with_a_units_line(tmp_path: Path) -> None:
    # Latin-1 names (an umlaut), then a line of units under them: the heights in mm
    x, h = _road(200)
    body = "\n".join(f"{a:.4f};{1000 * b:.6f}" for a, b in zip(x, h, strict=True))
    p = tmp_path / "win.csv"
    p.write_bytes(("Strecke;H\xf6he\nm;mm\n" + body + "\n").encode("latin-1"))
    left, _ = read_profile_text(p)
    assert np.allclose(left.height, h, atol=1e-9)
    assert np.allclose(read_profile_text(p, ("Strecke", "H\xf6he"))[0].height, h, atol=1e-9)


def test_a_header_names_unit_suffix(tmp_path: Path) -> None:
    x, h = _road(200)
    p = _write(tmp_path, "mm.csv", "distance_m,elevation_mm\n" + "\n".join(
        f"{a:.4f},{1000 * b:.6f}" for a, b in zip(x, h, strict=True)))  # fmt: skip
    left, _ = read_profile_text(p)
    assert np.allclose(left.height, h, atol=1e-9)


def test_units_are_judged_by_the_slope_not_the_height(tmp_path: Path) -> None:
    # an altitude of 583 m and a 3 % grade are a road; the same road's heights in mm read as metres are not
    x, h = _road(2000)
    hilly = 583.0 + 0.03 * x + h
    p = _write(tmp_path, "hilly.txt", "\n".join(f"{a:.4f} {b:.9f}" for a, b in zip(x, hilly, strict=True)))
    left, _ = read_profile_text(p)
    assert np.allclose(left.height, hilly, atol=1e-9)
    mm = _write(tmp_path, "mm.txt", "\n".join(f"{a:.4f} {1000 * b:.6f}" for a, b in zip(x, h, strict=True)))
    with pytest.raises(ScenarioError, match="--units") as exc:
        read_profile_text(mm)
    assert exc.value.key == str(mm)
    assert np.allclose(read_profile_text(mm, units=("m", "mm"))[0].height, h, atol=1e-9)


def test_grade_and_altitude_change_neither_the_iri_nor_the_psd_fit() -> None:
    # closed form: a constant slope g is the golden car's rest state [g, 0, g, 0] from its 11 m start, so Z1 - Z3
    # gains nothing; Welch removes each segment's linear trend, so a grade leaves the PSD
    x, h = _road(8000)
    flat, hilly = RoadProfile(distance=x, height=h), RoadProfile(distance=x, height=583.0 + 0.03 * x + h)
    a, b = iri(flat, 100.0), iri(hilly, 100.0)
    assert b.iri_m_per_km == pytest.approx(a.iri_m_per_km, rel=1e-9)
    assert [s.iri_m_per_km for s in b.segments] == pytest.approx([s.iri_m_per_km for s in a.segments], rel=1e-9)
    fa, fb = iso8608_fit(flat), iso8608_fit(hilly)
    assert fb.gd_n0_m3 == pytest.approx(fa.gd_n0_m3, rel=1e-6) and fb.waviness == pytest.approx(fa.waviness, abs=1e-6)


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b"", "the file is empty"), (b"   \n\n", "the file is empty"), (b"\x89PNG\r\n\x1a\n\x00\x00", "a binary file"),
     (b"distance,height\nabout,this road\n", "no line of numbers"), (b"0 0\n1 0\n\xff\xfe 1\n", "2 numbers, as on line 1")],
)  # fmt: skip
def test_unreadable_files_are_one_line_errors_on_the_command_line(tmp_path: Path, content: bytes, needle: str) -> None:
    f = tmp_path / "p.csv"
    f.write_bytes(content)
    res = runner.invoke(app, ["road", str(f), "--out", str(tmp_path / "out"), "--no-figures"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ridelab: error:") and needle in lines[0] and str(f) in lines[0]
    assert not (tmp_path / "out").exists()


def test_road_command_reads_a_headerless_export_with_columns_and_units(tmp_path: Path) -> None:
    import json

    x, h = _road(4000)
    f = _write(tmp_path, "run1.txt", "\n".join(f"{a / 0.3048:.6f}\t{b / 0.0254:.6f}\t{-b / 0.0254:.6f}" for a, b in
                                               zip(x, h, strict=True)))  # fmt: skip
    res = runner.invoke(app, ["road", str(f), "--units", "ft,in", "--out", str(tmp_path / "o"), "--no-figures"])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "o" / "road.json").read_text())
    ref = iri(RoadProfile(distance=x, height=h), 100.0).iri_m_per_km
    assert doc["iri_m_per_km"] == pytest.approx(ref, rel=1e-5) and doc["right"]["iri_m_per_km"] == pytest.approx(ref, rel=1e-5)


# --- uneven spacing -----------------------------------------------------------------------------------------------


def _iri_by_expm(x: np.ndarray, y: np.ndarray) -> float:
    """An independent IRI of an unevenly spaced profile: the real golden car stepped interval by interval with
    `scipy.linalg.expm` of the augmented matrix, the moving-average slope over the base ahead of each sample (the
    straight lines between samples), the start from the slope to the sample nearest 11 m; the length-weighted mean."""
    from scipy.linalg import expm

    A, B, C = golden_car()
    dx = float(np.median(np.diff(x)))
    base = max(1, round(IRI_BASE_M / dx)) * dx
    i11 = int(np.argmin(np.abs(x - x[0] - IRI_INIT_M)))
    s0 = (y[i11] - y[0]) / (x[i11] - x[0])
    z = np.array([s0, 0.0, s0, 0.0])
    total = length = 0.0
    for j in range(x.size - 1):
        if x[j] + base > x[-1] * (1 + 1e-12):
            break
        slope = (np.interp(x[j] + base, x, y) - y[j]) / base
        M = np.zeros((5, 5))
        h = (x[j + 1] - x[j]) / IRI_SPEED
        M[:4, :4], M[:4, 4] = A * h, B * h
        E = expm(M)
        z = E[:4, :4] @ z + E[:4, 4] * slope
        total += abs(C @ z) * (x[j + 1] - x[j])
        length += x[j + 1] - x[j]
    return 1000.0 * total / length


def test_uneven_spacing_iri_is_exact_per_interval() -> None:
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.uniform(0.1, 0.4, 1500))
    y = np.interp(x, *_road(3000, 0.25))
    r = iri(RoadProfile(distance=x, height=y), 1000.0)
    assert r.iri_m_per_km == pytest.approx(_iri_by_expm(x, y), rel=1e-10)


def test_uneven_spacing_of_a_long_sine_is_near_its_closed_form() -> None:
    # the straight lines between jittered samples 0.2-0.3 m apart of a 10 m sine: its closed form within 1 %
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.uniform(0.2, 0.3, 8000))
    r = iri(RoadProfile(distance=x, height=0.005 * np.sin(2 * np.pi * x / 10.0)), 100.0)
    assert r.iri_m_per_km == pytest.approx(sine_iri(0.005, 10.0, float(np.median(np.diff(x)))), rel=0.01)


def test_uneven_spacing_psd_is_the_resampled_profiles() -> None:
    x, h = _road(16000, 0.1)
    rng = np.random.default_rng(2)
    xu = np.sort(np.concatenate([x[::2], x[1::2][rng.random(x[1::2].size) < 0.5]]))  # (a sample in four dropped)
    even = iso8608_fit(RoadProfile(distance=x, height=h))
    uneven = iso8608_fit(RoadProfile(distance=xu, height=np.interp(xu, x, h)))
    assert uneven.gd_n0_m3 == pytest.approx(even.gd_n0_m3, rel=0.1)
    assert uneven.waviness == pytest.approx(even.waviness, abs=0.1)


def test_a_track_with_altitude_and_grade_simulates_from_its_first_sample(tmp_path: Path) -> None:
    # the truth is driven by the road's increments (and starts at rest on the track): an altitude added to every
    # height changes nothing, held or continuous
    import json

    x = np.arange(0.0, 120.0, 0.05)
    h = 0.02 * np.sin(2 * np.pi * x / 9.0) + 0.01 * x / 120.0
    outs = []
    for name, z, mode in (("low", h, "held"), ("high", 583.0 + h, "held"), ("low_c", h, "continuous"),
                          ("high_c", 583.0 + h, "continuous")):  # fmt: skip
        (tmp_path / f"{name}.csv").write_text("\n".join(f"{a:.2f} {b:.9f}" for a, b in zip(x, z, strict=True)))
        sc = tmp_path / f"{name}.toml"
        sc.write_text(f'[road]\nkind = "csv"\nfile = "{name}.csv"\n[plant]\nroad_input = "{mode}"\n[simulation]\n'
                      'controllers = ["passive"]\nduration = 10.0\ndiscard = 1.0\n[validation]\nenabled = false\n')  # fmt: skip
        res = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / name), "--no-figures"])
        assert res.exit_code == 0, res.output
        outs.append(json.loads((tmp_path / name / "metrics.json").read_text()))
    for a, b in ((outs[0], outs[1]), (outs[2], outs[3])):
        ra, rb = a["controllers"]["passive"]["rms"], b["controllers"]["passive"]["rms"]
        assert set(ra) >= {"body_acc", "pitch_acc", "susp_front", "tyre_rear"} and ra["body_acc"] > 0.1
        for key in ra:
            assert rb[key] == pytest.approx(ra[key], rel=1e-6, abs=1e-12), key


# --- ProVAL's ERD text format ---------------------------------------------------------------------------------------


def _erd(x_spacing: float, columns: list[np.ndarray], units: str = "mm      mm      ", x_units: str = "m",
         names: str = "Left    Right   ") -> str:  # fmt: skip
    """An ERD text file as the format describes it (UMTRI, "The ERD File Specification"; the layout of LTPP's
    profile files): ERDFILEV2.00, the format line (channels, samples, -1, 1, 5, the distance between samples, -1),
    keyword lines of an 8-character keyword and 8-character fields per channel, END, then the samples as text."""
    n = columns[0].size
    head = [
        "ERDFILEV2.00",
        f"{len(columns):7d},{n:7d},     -1,      1,      5,{x_spacing:13.6f},     -1,",
        "TITLE   a test section: run 1",
        f"SHORTNAM{names}",
        f"UNITSNAM{units}",
        f"XUNITS  {x_units}",
        "DATE    11/Apr/1997",
        "",
        "END",
    ]
    data = [" ".join(f"{c[k]:.4f}" for c in columns) for k in range(n)]
    return "\n".join(head + data) + "\n"


def test_an_erd_file_reads_its_channels_spacing_and_units(tmp_path: Path) -> None:
    x, h = _road(3000)
    p = _write(tmp_path, "run1.erd", _erd(0.25, [1000 * h, -1000 * h]))
    left, right = read_profile_text(p)
    assert right is not None
    assert np.allclose(left.distance, x, atol=1e-12) and np.allclose(left.height, h, atol=1e-7)
    assert np.allclose(right.height, -h, atol=1e-7)
    only = read_profile_text(p, ("Right",))
    assert only[1] is None and np.allclose(only[0].height, -h, atol=1e-7)
    # in feet and inches (ProVAL's US exports)
    q = _write(tmp_path, "run2.erd", _erd(0.25 / 0.3048, [h / 0.0254], units="in      ", x_units="ft", names="Left    "))
    l2, r2 = read_profile_text(q)
    assert r2 is None and np.allclose(l2.distance, x, atol=1e-4) and np.allclose(l2.height, h, atol=1e-5)  # (rounding)
    # the IRI equals the same profile read from ridelab's CSV
    assert iri(left, 100.0).iri_m_per_km == pytest.approx(iri(RoadProfile(distance=x, height=h), 100.0).iri_m_per_km,
                                                          rel=1e-4)  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "needle"),
    [(lambda t: t.replace("END\n", "EMD\n"), "ends in a line END"),
     (lambda t: t.rsplit("\n", 3)[0] + "\n", "3000 samples = 6000"),
     (lambda t: t.replace("UNITSNAMmm", "UNITSNAMkg"), "a length unit"),
     (lambda t: t.split("END\n")[0] + "END\n", "binary ERD"),
     (lambda t: t.replace(" 0.250000,", " 0.000000,"), "the distance between samples")],
)  # fmt: skip
def test_bad_erd_files_are_one_line_errors(tmp_path: Path, edit: object, needle: str) -> None:
    _, h = _road(3000)
    p = _write(tmp_path, "bad.erd", edit(_erd(0.25, [1000 * h, -1000 * h])))  # type: ignore[operator]
    with pytest.raises(ScenarioError) as exc:
        read_profile_text(p)
    assert needle in str(exc.value) and str(p) in str(exc.value)
