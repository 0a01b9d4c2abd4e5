"""Never trust a pointer or a byte the host hands over: garbage, freed and foreign FMU-state
pointers, corrupted and crafted serialized states, a short serialize buffer, calls the state
machines forbid (FMI 3.0 and the FMI 2.0 state table), and random call sequences; for the FMI
layer over the native core and over the Python core, FMI 3.0 and 2.0.

Every case and every sequence runs in its own forked process (tests/fixtures/fmi_abuse.py): a
crash or a hang fails the case it happened in.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pytest

from tests.fixtures.fmu_builds import built
from tests.fixtures.fork_server import run_path

HERE = Path(__file__).parent
ABUSE = HERE / "fixtures" / "fmi_abuse.py"
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
KINDS = [("native", 3), ("native", 2), ("python", 3), ("python", 2)]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("abuse")
    out = {}
    for core, v in KINDS:
        fmu = built(core, fmi_version=v)   # the run's shared build of the variant
        x = d / f"{core}{v}"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(x)
        out[core, v] = x
    return out


def run(mode: str, fmu_dir: Path, args: dict):
    # a child of the warm parent (tests/fixtures/fork_server.py), ended after 1200 s
    r = run_path(ABUSE, mode, str(fmu_dir), json.dumps(args), timeout=1200)
    assert r.returncode == 0, f"{mode} failed ({r.returncode}):\n{r.stdout[-3000:]}\n" \
                              f"{r.stderr[-3000:]}"
    return json.loads(r.stdout.split("RESULT ", 1)[1])


@pytest.fixture(scope="module")
def cases(fmus):
    """The case runs of each FMU (one per FMU, shared by the tests that read its cases: the
    FMI 2.0 state table is among the cases of the 2.0 runs)."""
    made: dict = {}

    def get(core: str, v: int) -> dict:
        if (core, v) not in made:
            made[core, v] = run(f"cases{v}", fmus[core, v], dict(seed=20, flips=400))
        return made[core, v]
    return get


def _out(res: dict, name: str):
    r = res[name]
    assert r["rc"] == 0, (name, r)   # no crash (a signal), no hang ("timeout")
    assert "exception" not in (r["out"] if isinstance(r["out"], dict) else {}), (name, r)
    return r["out"]


@pytest.mark.slow
@pytest.mark.parametrize("core,v", KINDS)
def test_state_pointers_and_serialized_states_are_never_trusted(cases, core, v):
    res = cases(core, v)
    for k in ("me", "cs"):
        for case in ("garbage", "freed"):
            o = _out(res, f"{case} {k}")
            assert o["status"] == [ERROR] * len(o["status"]), (case, k, o)
            assert "is not a state of this instance" in o["message"] and o["unchanged"]
        o = _out(res, f"foreign {k}")
        # another instance's state (set, free, size) and the state passed instead of its
        # address (what fmusim's state-file options do): refused; the owner's state survives
        assert o["status"] == [ERROR] * 4 and o["unchanged"] and o["own_state_ok"] == OK, o
        o = _out(res, f"corrupted {k}")
        assert o["accepted"] == 0 and o["good"] == OK, o   # 400 random flips, none accepted
        assert o["short"] == ERROR and o["empty"] == ERROR
        o = _out(res, f"crafted {k}")
        for name, r in o.items():
            if name not in ("unchanged", "restored P_heat", "in range"):
                assert r[0] == ERROR and r[1], (name, r)
        assert o["in range"][0] == OK and o["restored P_heat"] == [OK, 2.5]
        assert "time inf is not finite" in o["time inf"][1]
        assert "P_heat = -1 W is out of range; allowed: [0, inf) W" in o["P_heat < 0"][1]
        assert "T_amb = 1000 K is out of range" in o["T_amb out of range"][1]
        assert "from a" in o["other interface"][1] and o["unchanged"]
        assert _out(res, f"short buffer {k}") == [ERROR, OK]
        first, second, msg = _out(res, f"second terminate {k}")
        assert (first, second) == (OK, ERROR) and "not allowed in state Terminated" in msg


@pytest.mark.slow
@pytest.mark.parametrize("core", ["native", "python"])
def test_fmi2_state_table(cases, core):
    res = cases(core, 2)
    me = _out(res, "state table me")
    assert me == {"GetReal before initialization": ERROR, "Terminate in Instantiated": ERROR,
                  "DoStep in ME": ERROR}
    cs = _out(res, "state table cs")
    assert cs == {
        "GetReal before initialization": ERROR, "Terminate in Instantiated": ERROR,
        "GetRealStatus in Instantiated": ERROR, "NewDiscreteStates in CS": ERROR,
        "discarded step": DISCARD,
        # StepFailed: only getters, the status, a restored state, Terminate or Reset
        "DoStep after Discard": ERROR, "SetReal after Discard": ERROR,
        "GetReal after Discard": OK, "GetRealStatus after Discard": OK,
        "SetFMUstate after Discard": OK, "DoStep after restore": OK,
        "Terminate": OK, "second Terminate": ERROR, "DoStep after Terminate": ERROR}


def _check_sequences(results: list[dict], n: int) -> dict[str, int]:
    assert len(results) == n
    crashes = [r for r in results if r["rc"] != 0]
    assert not crashes, crashes[:3]   # a signal or "timeout"
    broken = [r for r in results if isinstance(r["out"], dict)]
    assert not broken, broken[:3]
    calls = forbidden = 0
    modes = set()
    for r in results:
        for name, st, mode, allowed in r["out"]:
            calls += 1
            modes.add(mode)
            if not allowed:
                forbidden += 1
                assert st == ERROR, f"{name} in {mode} returned {st}: forbidden, must be Error"
    return dict(calls=calls, forbidden=forbidden, modes=len(modes))


#: per core: sequences (each in its own process; the Python core starts an interpreter in each,
#: so it gets fewer), the seed, and the calls and forbidden calls the sequences must hold. The
#: Python core's full count runs in the long set (.ci/run); the quick set draws a third of it.
SEQUENCES = {"native": dict(n=300, seed=2026, calls=8000, forbidden=3000),
             "python": dict(n=8, seed=2126, calls=60, forbidden=60),
             "python full": dict(n=24, seed=2126, calls=200, forbidden=200)}


def _random_sequences(fmus, core: str, v: int, q: dict) -> None:
    stats = _check_sequences(run(f"random{v}", fmus[core, v],
                                 dict(seed=q["seed"] + v, n=q["n"], length=30)), q["n"])
    assert stats["calls"] > q["calls"] and stats["forbidden"] > q["forbidden"], stats
    if core == "native":   # with 300 sequences every mode of the state machine is reached
        assert stats["modes"] == (6 if v == 3 else 7), stats


@pytest.mark.slow
@pytest.mark.parametrize("core,v", KINDS)
def test_random_call_sequences(fmus, core, v):
    """Random FMI call sequences, half Model Exchange, half Co-Simulation: no crash, no hang,
    every forbidden call an Error."""
    _random_sequences(fmus, core, v, SEQUENCES[core])


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("v", [3, 2])
def test_random_call_sequences_python_core_full_count(fmus, v):
    """The Python core's random call sequences at their full count (24 a version)."""
    _random_sequences(fmus, "python", v, SEQUENCES["python full"])
