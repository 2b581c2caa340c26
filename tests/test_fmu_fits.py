"""FMUs and fits: a fit made at start-up is logged and cached for the next process; `fracimp build --set`
bakes start values and their fits into the FMU, which then starts without fitting and still refuses bad
values. FMUs run in child processes (tests/conftest.py, run_case); fits are order 1 (a fraction of a second)."""

import json
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from conftest import run_case
from fmpy import read_model_description

from fracimp_fmu.fmi.build import SCRIPTS_DIR, build_fmu
from fracimp_fmu.fractional import cache

BAKED = {"r": 0.8, "order": 1, "f_high": 80.0}


def _start(fmu, cache_dir, params=None, read=()):
    import os

    env = {**os.environ, cache.CACHE_ENV: str(cache_dir)}
    return run_case("case_startup.py", {"fmu": str(fmu), "params": params or {}, "read": list(read)}, env=env)


def _messages(result):
    return [m["message"] for m in result["log"]]


def test_a_non_table_fit_is_made_once_logged_and_reused_by_the_next_process(fmus, tmp_path):
    params = {"r": 0.83, "order": 1}
    first = _start(fmus["FractionalImpedance"], tmp_path / "cache", params)
    assert first["statuses"] == {"setup": 0, "enter": 0, "set": 0, "exit": 0} and first["step"] == 0
    fitting = [m for m in _messages(first) if "s^-0.83" in m]
    assert len(fitting) == 2 and fitting[0].startswith("fitting s^-0.83, band 1-100 Hz, order 1")
    assert "took" in fitting[1] and all(m["status"] == "OK" for m in first["log"])
    (filt,) = first["filters"]
    assert "fitted at start-up" in filt["label"]
    assert len(list((tmp_path / "cache" / "fits").glob("*.json"))) == 1
    second = _start(fmus["FractionalImpedance"], tmp_path / "cache", params)
    assert second["statuses"]["exit"] == 0 and not [m for m in _messages(second) if "fitting" in m]
    (again,) = second["filters"]
    assert "from the fit cache" in again["label"]
    assert (again["num"], again["den"], again["scale"]) == (filt["num"], filt["den"], filt["scale"])


@pytest.fixture(scope="module")
def baked_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("baked")
    return build_fmu(SCRIPTS_DIR / "FractionalImpedance.py", out, BAKED)


def test_baked_start_values_are_in_the_model_description(baked_fmu):
    starts = {v.name: v.start for v in read_model_description(baked_fmu).modelVariables}
    assert float(starts["r"]) == 0.8 and int(starts["order"]) == 1 and float(starts["f_high"]) == 80.0
    assert float(starts["K_d"]) == 1200.0  # not set: the core's default
    with zipfile.ZipFile(baked_fmu) as z:
        (name,) = [n for n in z.namelist() if n.endswith(".coefficients.json")]
        doc = json.loads(z.read(name))
        (baked,) = [n for n in z.namelist() if n.endswith("fractional/data/baked_fits.json")]
        fits = json.loads(z.read(baked))["fits"]
    assert doc["parameters"] == BAKED
    assert [f["key"][:4] for f in fits] == [[0.8, 1.0, 80.0, 1]]


def test_a_baked_fmu_starts_with_its_filters_without_fitting_and_refuses_bad_values(baked_fmu, tmp_path):
    got = _start(baked_fmu, tmp_path / "empty-cache", read=BAKED)
    assert got["statuses"]["exit"] == 0 and got["step"] == 0
    assert got["starts"] == BAKED and _messages(got) == []
    assert not (tmp_path / "empty-cache").exists()  # no fit: nothing looked up in the user's cache
    (filt,) = got["filters"]
    assert filt["label"].endswith("baked into this FMU")
    key = cache.cache_key(0.8, (1.0, 80.0), 1, cache.DEFAULT_T, cache.DEFAULT_RATE_RATIO)
    with zipfile.ZipFile(baked_fmu) as z:
        (baked,) = [n for n in z.namelist() if n.endswith("fractional/data/baked_fits.json")]
        (entry,) = json.loads(z.read(baked))["fits"]
    assert entry["key"] == list(key) and entry["filter"]["den"] == filt["den"]
    assert np.max(np.abs(np.roots(filt["den"]))) < 1.0
    bad = _start(baked_fmu, tmp_path / "empty-cache", {"r": 2.5})
    assert bad["statuses"]["set"] != 0 or bad["statuses"]["exit"] != 0
    assert any("r = 2.5" in m and "[0, 2)" in m for m in _messages(bad))


def test_build_refuses_a_bad_set_naming_the_nearest(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "build", "--out", str(tmp_path),
                           "--set", "FractionalImpedance.f_hihg=80", "FractionalImpedance"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "did you mean 'f_high'" in proc.stderr and not list(tmp_path.iterdir())
    proc = subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "build", "--out", str(tmp_path),
                           "--set", "MotorPlant.M=2", "FractionalImpedance"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "MotorPlant is not among the FMUs to build" in proc.stderr


def test_fracimp_run_shows_a_fit_made_at_start_up(fmus, tmp_path):
    import os

    system = tmp_path / "loop.toml"
    system.write_text(f"""
[experiment]
stop_time = 0.01

[instances.plant]
fmu = "{fmus['MotorPlant']}"
step = 1e-4

[instances.controller]
fmu = "{fmus['FractionalImpedance']}"
step = 5e-4
parameters = {{ r = 0.87, order = 1 }}

[[connections]]
from = "plant.x"
to = "controller.x"

[[connections]]
from = "controller.F_m"
to = "plant.F_m"
""")
    env = {**os.environ, cache.CACHE_ENV: str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "run", str(system), "--no-progress"],
                          capture_output=True, text=True, timeout=240, env=env)
    assert "controller: fitting s^-0.87, band 1-100 Hz, order 1" in proc.stderr, proc.stderr[-2000:]
    assert "took" in proc.stderr and "0.01 s simulated" in proc.stdout


def test_the_cross_check_reference_of_a_baked_fmu_uses_its_start_values():
    from fracimp_fmu.control import FractionalImpedance
    from fracimp_fmu.fmi.baked import with_starts
    from fracimp_fmu.fmi.build import load_slave_class
    from fracimp_fmu.fmi.crosscheck import reference_run

    slave = load_slave_class(SCRIPTS_DIR / "FractionalImpedance.py")
    slave.core = with_starts(slave.core, {"r": 1.0, "K_d": 5000.0})
    inputs, reference, step = reference_run(slave, stop_time=0.02)
    core = FractionalImpedance(r=1.0, K_d=5000.0)
    F = [core.output_values()[0]] + [core.step(t, step, [x, v])[0] for t, x, v in
                                     zip(inputs["time"][:-1], inputs["x"][:-1], inputs["v_ref"][:-1])]
    assert np.array_equal(reference["F_m"], F) and np.any(np.array(F) != 0.0)
    with pytest.raises(ValueError, match="FractionalImpedance has no parameter q"):
        with_starts(FractionalImpedance, {"q": 1.5})


def test_an_fmu_fits_at_start_up_with_numpy_only(fmus, tmp_path):
    """The fast fit runs inside the FMU where scipy (and the installed package) cannot be imported."""
    import os

    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(PYTHONNOUSERSITE="1", **{cache.CACHE_ENV: str(tmp_path / "cache")})
    r = run_case("case_numpy_only.py", {"fmu": str(fmus["FractionalImpedance"]), "h": 5e-4, "n": 3,
                                        "inputs": {"x": [0.0, 1e-4, 2e-4], "v_ref": [0.0] * 3},
                                        "blocked": ["fracimp_fmu", "scipy", "matplotlib", "pythonfmu"],
                                        "params": {"r": 0.81, "order": 1}},
                 env=env, cwd=tmp_path, python_flags=["-I", "-s"])
    assert r["error"] is None and r["blocked_attempts"] == [], (r["error"], r["blocked_attempts"], r["log"])
    assert r["statuses"]["exit"] == 0 and r["step_status"] == 0, r["log"]
    assert any(m["message"].startswith("fitting s^-0.81") for m in r["log"])
    assert len(list((tmp_path / "cache" / "fits").glob("*.json"))) == 1


@pytest.mark.parametrize("m", [3, 5, 8])
def test_an_fmu_at_rate_ratio_3_to_8_fits_from_the_map_not_by_gspo(fmus, tmp_path, m):
    got = _start(fmus["FractionalImpedance"], tmp_path / "cache", {"r": 0.8, "rate_ratio": m})
    assert got["statuses"]["exit"] == 0 and got["step"] == 0
    (fitted,) = [msg for msg in _messages(got) if msg.startswith("fitted s^-0.8")]
    assert f"rate_ratio = {m}: warm-start route" in fitted, fitted
