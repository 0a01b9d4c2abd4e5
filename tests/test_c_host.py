"""The tcp-muscle FMU (FMI 3.0) on both model cores in a C host, a non-Python process (each run
in a subprocess).

A crash of the binary kills only the subprocess, so it shows up as a failed
assertion on the return code, not as a dead test runner.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tcp_muscle.fmu_build.core_build import fmi_headers
from tcp_muscle.fmu_build.environment import ENV_FILE
from tests.fixtures.fmu_builds import built

HERE = Path(__file__).parent
FMI3_HEADERS = fmi_headers()
ERROR, FATAL = 3, 4  # fmi3Error, fmi3Fatal
#: (core, causality) of the FMUs under test
KINDS = [("python", "isotonic"), ("native", "isotonic"), ("python", "isometric"),
         ("native", "isometric")]


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TCP_MUSCLE_PYTHON")}
    env.pop("PYTHONPATH", None)
    env.pop("PYTHONHOME", None)
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("c_host")


@pytest.fixture(scope="module")
def host(work: Path) -> Path:
    exe = work / "host"
    cmd = ["cc", "-Wall", "-Wextra", "-Werror", "-O1", f"-I{FMI3_HEADERS}",
           str(HERE / "c_host" / "host.c")]
    subprocess.run([*cmd, "-o", str(exe), "-ldl"], check=True)
    return exe


def _token(fmu_dir: Path) -> str:
    xml = (fmu_dir / "modelDescription.xml").read_text()
    return re.search(r'instantiationToken="([^"]+)"', xml).group(1)


def _run_host(host: Path, fmu_dir: Path, *args: str, env: dict | None = None) -> str:
    mid = fmu_dir.name
    res = subprocess.run(
        [str(host), str(fmu_dir), mid, _token(fmu_dir), *args],
        capture_output=True,
        text=True,
        env=env or _clean_env(),
    )
    assert res.returncode == 0, f"host exit {res.returncode}\n{res.stdout}\n{res.stderr}"
    assert res.stdout.rstrip().endswith("DONE ok"), res.stdout
    return res.stdout


def _results(out: str) -> list[dict[str, float]]:
    return [
        {k: float(v) for k, v in re.findall(r"(\w+)=(\S+)", line)}
        for line in out.splitlines()
        if line.startswith("RESULT ")
    ]


# ------------------------------------------------------------------ the tcp-muscle FMUs


def _extracted(work: Path, core: str, causality: str) -> Path:
    """The FMU of one core and causality, built once per module and extracted (directory =
    identifier)."""
    mid = "TCPMuscle" if causality == "isotonic" else "TCPMuscleIsometric"
    base = work / "muscle" / core
    if not (base / mid).exists():
        fmu = built(core, f"{mid}.fmu", causality=causality)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(base / mid)
    return base / mid


@pytest.fixture(scope="module", params=KINDS, ids=["-".join(k) for k in KINDS])
def muscle(request: pytest.FixtureRequest, work: Path) -> Path:
    """The tcp-muscle FMU of each (core, causality) of :data:`KINDS`, extracted."""
    return _extracted(work, *request.param)


@pytest.fixture(scope="module", params=["python", "native"])
def isotonic(request: pytest.FixtureRequest, work: Path) -> Path:
    """The isotonic FMU on each core, extracted."""
    return _extracted(work, request.param, "isotonic")


@pytest.fixture(scope="module")
def python_fmu(work: Path) -> Path:
    """The isotonic FMU on the Python core (the embedded interpreter's environment)."""
    return _extracted(work, "python", "isotonic")


def _vr(fmu_dir: Path, name: str) -> int:
    xml = (fmu_dir / "modelDescription.xml").read_text()
    return int(re.search(rf'name="{re.escape(name)}" valueReference="(\d+)"', xml).group(1))


@pytest.mark.parametrize("prefill", ["wrong", "sentinel"])
@pytest.mark.parametrize("mode", ["events", "cs"])
def test_c_host_event_loop_flags_written(host: Path, muscle: Path, mode: str,
                                         prefill: str) -> None:
    """The FMI 3.0 ME event loop (and CS stepping) with every output flag pre-filled with the
    value that derails the host (or a sentinel byte): the loop ends, no flag is unwritten, no
    event or termination is reported, and T follows the closed form of the integration; a
    second instance after fmi3FreeInstance, in the same process, gives the same result."""
    from tcp_muscle.model import presets, thermal

    d = muscle
    P, dt, t_end = 1.0, 0.01, 30.0
    vr_T = _vr(d, "T")
    out = _run_host(
        host, d, "--mode", mode, "--prefill", prefill, "--set", f"{_vr(d, 'P_heat')}={P}",
        "--get", str(vr_T), "--t-end", str(t_end), "--dt", str(dt), "--runs", "2",
        "--max-iterations", "20",
    )  # fmt: skip
    assert "UNWRITTEN" not in out and "LOOP_BOUND" not in out, out
    for line in re.findall(r"^EVENTS (.*)$", out, re.M):
        ev = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}
        assert ev["terminated"] == 0 and ev["entries"] == 0 and ev["bounded"] == 0, ev
        if mode == "events":
            assert ev["updates"] == 1, ev  # one fmi3UpdateDiscreteStates after initialisation
    r, again = _results(out)
    assert [r["run"], again["run"]] == [0, 1]
    assert {k: v for k, v in again.items() if k != "run"} == \
        {k: v for k, v in r.items() if k != "run"}
    assert r["t"] == pytest.approx(t_end, rel=1e-12)
    p = presets.paper_3x3()
    T0, T_inf = p.T_ref, thermal.steady_temperature(p, P, p.T_ref)
    tau = thermal.time_constant(p)
    n = round(t_end / dt)
    if mode == "events":  # explicit Euler of the host
        expected = T_inf + (T0 - T_inf) * (1 - dt / tau) ** n
    else:  # the FMU's exact step of the linear ODE
        expected = T_inf + (T0 - T_inf) * math.exp(-t_end / tau)
    assert r[f"vr{vr_T}"] == pytest.approx(expected, rel=1e-12)


def test_c_host_bad_input_is_an_error_and_the_host_goes_on(host: Path, isotonic: Path) -> None:
    """A negative heating power set after the integration is refused by fmi3SetFloat64 with an
    error naming the input, its value and the allowed range; the derivative and the outputs
    still answer, and a second instance runs after the first is freed."""
    d = isotonic
    vr_P = _vr(d, "P_heat")
    out = _run_host(
        host, d, "--set", f"{vr_P}=1", "--get", str(_vr(d, "length")),
        "--trigger", f"{vr_P}=-1", "--expect", "error",
    )  # fmt: skip
    trig = re.search(r"^TRIGGER run=0 set=(\d) der=(\d) get=(\d)$", out, re.M)
    assert trig, out
    assert tuple(map(int, trig.groups())) == (ERROR, 0, 0), out
    assert re.search(rf"^LOG status={ERROR} .*P_heat.*-1.*\[0, inf\) W", out, re.M), out
    assert "FREE run=0" in out and "RUN 1 instantiated" in out
    assert len(_results(out)) == 2


@pytest.mark.parametrize("mode", ["euler", "cs"])
def test_c_host_wrong_token_is_refused(host: Path, isotonic: Path, mode: str) -> None:
    d = isotonic
    res = subprocess.run(
        [str(host), str(d), d.name, "{00000000-wrong-token}", "--mode", mode, "--runs", "1",
         "--expect", "instantiate-fail"],
        capture_output=True, text=True, env=_clean_env(),
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert re.search(rf"^LOG status={ERROR} .*instantiationToken '{{00000000-wrong-token}}' "
                     rf"does not match the FMU's '{re.escape(_token(d))}'", res.stdout, re.M), \
        res.stdout
    assert "RUN 0 NULL" in res.stdout


def test_c_host_missing_numpy_names_interpreter_and_settings(host: Path, python_fmu: Path,
                                                             work: Path) -> None:
    """numpy missing in the environment the embedded Python uses: a fatal message naming that
    interpreter (not a made-up one) and the two settings that fix it."""
    bare = work / "bare-venv"  # a Python of the same version without numpy
    if not bare.exists():
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    d = python_fmu
    res = subprocess.run(
        [str(host), str(d), d.name, _token(d), "--runs", "1", "--expect", "instantiate-fail"],
        capture_output=True, text=True,
        env=_clean_env(TCP_MUSCLE_PYTHONHOME=str(bare)),
    )  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    fatal = [ln for ln in res.stdout.splitlines() if ln.startswith(f"LOG status={FATAL} ")]
    assert fatal, res.stdout
    msg = fatal[0]
    assert "cannot import 'numpy'" in msg, msg
    assert f"embedded Python {bare}/bin/python3" in msg, msg
    assert f"sys.prefix={bare}" in msg, msg
    assert "TCP_MUSCLE_PYTHONHOME" in msg and "TCP_MUSCLE_PYTHONPATH" in msg, msg
    assert "PythonFMU" not in msg.split("|")[0], msg
    # the setting named in the message fixes it: the build's environment holds numpy
    out = _run_host(host, d, "--runs", "1", env=_clean_env(TCP_MUSCLE_PYTHONHOME=sys.prefix))
    assert "RUN 0 instantiated" in out


def test_c_host_environment_discovery_warnings(host: Path, python_fmu: Path, work: Path) -> None:
    """In a host without Python, the FMU finds its interpreter itself: without the recorded
    environment it warns and falls back to libpython's default prefix (which has numpy here);
    a TCP_MUSCLE_PYTHONHOME without bin/python3 and a TCP_MUSCLE_PYTHONPATH entry that does
    not exist are warnings naming them; the run goes on."""
    d = python_fmu
    moved = work / f"noenv-{d.parent.name}" / d.name
    if not moved.exists():
        moved.parent.mkdir(parents=True)
        subprocess.run(["cp", "-r", str(d), str(moved)], check=True)
        (moved / "resources" / ENV_FILE).unlink()
    out = _run_host(host, moved, "--runs", "1")
    assert re.search(r"^LOG status=1 .*no .*tcp_muscle_python\.json and TCP_MUSCLE_PYTHONHOME "
                     r"unset", out, re.M), out
    assert "RUN 0 instantiated" in out
    empty = work / "empty-home"
    empty.mkdir(exist_ok=True)
    missing = work / "no-such-dir"
    out = _run_host(host, d, "--runs", "1", env=_clean_env(
        TCP_MUSCLE_PYTHONHOME=str(empty), TCP_MUSCLE_PYTHONPATH=str(missing)))
    assert re.search(rf"^LOG status=1 .*TCP_MUSCLE_PYTHONHOME={re.escape(str(empty))} holds no "
                     r"bin/python3", out, re.M), out
    assert re.search(rf"^LOG status=1 .*TCP_MUSCLE_PYTHONPATH entry {re.escape(str(missing))} "
                     r"does not exist", out, re.M), out
    assert "RUN 0 instantiated" in out


def _only(dists: list[str], folder: Path) -> Path:
    """A folder holding exactly the import packages of the distributions ``dists`` (symbolic
    links into this environment's site-packages): a stand-in for ``pip install`` of them."""
    import importlib.metadata as md

    folder.mkdir(parents=True, exist_ok=True)
    for name in dists:
        dist = md.distribution(name)
        for top in {f.parts[0] for f in dist.files or ()
                    if not f.parts[0].endswith((".dist-info", ".egg-info", ".."))
                    and f.parts[0] != "__pycache__"}:
            src = Path(dist.locate_file(top))
            if src.exists() and not (folder / top).exists():
                (folder / top).symlink_to(src)
    return folder


def test_c_host_requirements_txt_is_enough(host: Path, python_fmu: Path, work: Path) -> None:
    """The Python-backed FMU instantiates and steps in an interpreter that holds exactly the
    distributions of its resources/requirements.txt, and fails without one of them."""
    reqs = [ln.split("==")[0] for ln in
            (python_fmu / "resources" / "requirements.txt").read_text().splitlines() if ln]
    assert {"numpy", "scipy"} <= set(reqs), reqs
    bare = work / "bare-venv"  # a Python of the same version without numpy
    if not bare.exists():
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    exact = _only(reqs, work / "exact-requirements")
    out = _run_host(host, python_fmu, "--runs", "1", env=_clean_env(
        TCP_MUSCLE_PYTHONHOME=str(bare), TCP_MUSCLE_PYTHONPATH=str(exact)))
    assert "RUN 0 instantiated" in out
    # one requirement fewer (numpy alone, as the FMU once listed): instantiation fails
    fewer = _only(["numpy"], work / "numpy-only")
    res = subprocess.run(
        [str(host), str(python_fmu), python_fmu.name, _token(python_fmu), "--runs", "1",
         "--expect", "instantiate-fail"], capture_output=True, text=True,
        env=_clean_env(TCP_MUSCLE_PYTHONHOME=str(bare), TCP_MUSCLE_PYTHONPATH=str(fewer)))
    assert res.returncode == 0, res.stdout + res.stderr
    assert "cannot import 'scipy" in res.stdout, res.stdout
