"""Hostile station files and command lines are refused cleanly.

Whatever a station file or a ``--set`` value holds, loading it either succeeds or raises a
StationError whose message starts with its source (``FILE:LINE:COL: `` or ``FILE: ``);
through the CLI: exit 2, one line ``hilsplc: error: ...`` on stderr, no traceback, within
400 MB of address space (the subprocesses run under RLIMIT_AS: the largest station the bounds allow,
150,000 YAML nodes, takes about 100 MB to compose, and the suite's coverage run traces these processes
too) and a generous hang guard.
The malformed files come from ``tests/hostile.py`` (mutations of the real stations); this module is the
one place the whole corpus is checked (in process; the fast tier, ``-m "not slow"``, checks the mutations of
two stations and the whole files). The CLI cases run ``hilsplc.cli.main`` in process too, except a sample
of them (:data:`CLI_SAMPLE`, the ones that would exhaust memory or time if a limit failed) that run the
real ``hilsplc`` command in subprocesses under the address-space limit.
"""
from __future__ import annotations

import re
import resource
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml
from conftest import ROOT
from hostile import HOSTILE_VALUES, MUTATIONS, STATIONS, WHOLE_FILES, malformed_stations, mutate
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilsplc.contract.clock import VirtualClock
from hilsplc.contract.params import Param
from hilsplc.errors import StationError, UsageError
from hilsplc.station import spec as station_mod
from hilsplc.station.assembly import build
from hilsplc.station.spec import check_runnable, load_station
from hilsplc.station.yamlsrc import MAX_ALIAS_NODES, MAX_BYTES, MAX_DEPTH, MAX_NODES, loads

HILS = ROOT / "stations/sim-exp1-hils.yaml"
HARDWARE = ROOT / "stations/sim-exp1-hils-serial-scale.yaml"
HILSPLC = str(Path(sys.executable).with_name("hilsplc"))
ADDRESS_SPACE = 400 * 1024 * 1024
HANG_GUARD = 20.0  # seconds: a hang guard only (the runs take well under a second)


def refused(path: Path, registry, overrides=()) -> StationError | None:
    """Load and build the station at ``path``: None when valid, its StationError when refused.

    Any other exception fails the test, as does a message without the source prefix or over
    one line."""
    try:
        build(load_station(path, registry, overrides), VirtualClock())
    except StationError as exc:
        msg = str(exc)
        assert "\n" not in msg and "\r" not in msg, msg
        src = re.escape(str(path))
        assert re.match(rf"({src}(:\d+:\d+)?|--set [^\n]*?): ", msg), msg
        return exc
    return None


# ---- every malformed file of the generator, in process: the one check of the whole corpus ----

FAST_BASES = (HILS.stem, HARDWARE.stem)
"""The stations whose mutations the fast tier checks (with the whole files); the others' are ``slow``, and
``no_cover`` (pytest-cov: not traced, which makes them 3 times slower): the same code refuses them as the
fast ones, whose coverage counts."""
OTHER_BASES = (pytest.mark.slow, pytest.mark.no_cover)
CORPUS = [pytest.param(n, d, id=n, marks=() if "/" not in n or n.split("/")[0] in FAST_BASES else OTHER_BASES)
          for n, d in malformed_stations()]


@pytest.mark.parametrize("name, data", CORPUS)
def test_every_malformed_file_is_refused(registry, tmp_path, name, data):
    path = tmp_path / "station.yaml"
    path.write_bytes(data)
    assert refused(path, registry) is not None, f"{name} was accepted"


def test_the_generator_covers_every_station_file():
    names = [n for n, _ in malformed_stations()]
    assert len(names) == len(STATIONS) * len(MUTATIONS) + len(WHOLE_FILES) >= 400
    assert len(set(names)) == len(names)


def test_the_real_stations_are_still_valid(registry):
    for path in STATIONS:
        assert refused(path, registry) is None, path


# ---- the property test: random mutations of random real stations ----

_TREE_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20), st.text(alphabet=st.characters(max_codepoint=0x9f), max_size=5),
    st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
    st.sampled_from(["1 ms", "10 deg/s", "3 N", "-1", "1e999", "nan", "virtual", "sim.testbed", "hils.dynamics"]),
)


def _paths(tree, prefix=()):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))


@st.composite
def _tree_mutation(draw, base: bytes) -> bytes:
    """Replace, delete or add a key of the parsed station, or replace a whole section; dump as YAML."""
    tree = yaml.safe_load(base)
    paths = list(_paths(tree))
    path = draw(st.sampled_from(paths))
    parent = tree
    for k in path[:-1]:
        parent = parent[k]
    action = draw(st.sampled_from(["replace", "delete", "add", "section"]))
    if action == "replace":
        parent[path[-1]] = draw(_TREE_VALUES)
    elif action == "delete":
        del parent[path[-1]]
    elif action == "add":
        parent[draw(st.text(min_size=1, max_size=8))] = draw(_TREE_VALUES)
    else:
        tree[draw(st.sampled_from(list(tree)))] = draw(_TREE_VALUES)
    return yaml.safe_dump(tree, allow_unicode=True).encode("utf-8", "surrogatepass")


@st.composite
def _byte_mutation(draw, base: bytes) -> bytes:
    """Insert hostile YAML or random bytes at a random place, or cut a random range."""
    at = draw(st.integers(0, len(base)))
    action = draw(st.sampled_from(["snippet", "bytes", "cut", "mutation"]))
    if action == "snippet":
        snippets = list(HOSTILE_VALUES.values()) + [b": ", b"\n- ", b"&a ", b"*a", b"<<: *a", b"{"]
        snippet = draw(st.sampled_from(snippets))
        return base[:at] + snippet + base[at:]
    if action == "bytes":
        return base[:at] + draw(st.binary(min_size=1, max_size=8)) + base[at:]
    if action == "cut":
        return base[:at] + base[at + draw(st.integers(1, 200)):]
    return MUTATIONS[draw(st.sampled_from(sorted(MUTATIONS)))](base)


@st.composite
def _malformed(draw) -> bytes:
    base = draw(st.sampled_from(STATIONS)).read_bytes()
    data = draw(st.one_of(_tree_mutation(base), _byte_mutation(base)))
    if draw(st.booleans()):  # and sometimes a second mutation on top
        data = draw(_byte_mutation(data))
    return data


@pytest.mark.no_cover
@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=_malformed())
def test_property_a_mutated_station_loads_or_is_refused_with_its_location(registry, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "station.yaml"
        path.write_bytes(data)
        refused(path, registry)


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.one_of(st.sampled_from(["station.name", "scan.period", "blocks.dynamics.d", "devices.carriage.signals",
                                      "blocks.dynamics.d.x", "devices.testbed.type", "record.dir", "scan.realtime.cpus",
                                      "devices.new", "blocks.new.type"]), st.text(max_size=12)),
       value=st.one_of(st.text(max_size=30), st.sampled_from([v.decode() for v in HOSTILE_VALUES.values()])))
def test_property_a_set_override_applies_or_is_refused_with_its_location(registry, key, value):
    refused(HILS, registry, [f"{key}={value}"])


# ---- the limits, one by one ----

def test_nesting_at_the_limit_loads_and_one_level_more_is_refused():
    inner = loads("[" * MAX_DEPTH + "]" * MAX_DEPTH)
    for _ in range(MAX_DEPTH - 1):
        inner = inner[0]
    assert inner == []
    with pytest.raises(StationError, match=f"nested more than {MAX_DEPTH} levels"):
        loads("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))


def test_aliases_count_each_time_they_expand():
    ten = "a: &a [1, 2, 3, 4, 5, 6, 7, 8, 9]\n"
    loads(ten + "b: [" + ", ".join(["*a"] * 100) + "]\n")  # about 1,000 nodes
    bomb = ten + "b: &b [" + ", ".join(["*a"] * 100) + "]\nc: [" + ", ".join(["*b"] * 100) + "]\n"
    with pytest.raises(StationError, match=f"aliases expand to more than {MAX_ALIAS_NODES} YAML nodes"):
        loads(bomb)  # 100,000 nodes from a 1 kB text


def test_a_station_of_more_written_nodes_than_the_bound_is_refused():
    with pytest.raises(StationError, match=f"more than {MAX_NODES} YAML nodes"):
        loads("a: [" + ", ".join(["1"] * MAX_NODES) + "]\n")


def test_recursive_aliases_are_refused():
    for text in ("a: &a [*a]", "a: &a {b: *a}", "a: &a {<<: *a}"):
        with pytest.raises(StationError, match="recursive alias"):
            loads(text, "x.yaml")


def test_a_file_over_the_size_limit_is_refused_before_parsing(registry, tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"[" * (MAX_BYTES + 1))  # would be deep nesting, if it were parsed
    with pytest.raises(StationError, match="file too large") as info:
        load_station(path, registry)
    assert str(info.value).startswith(f"{path}: ")


def test_a_utf8_bom_is_allowed_and_kept_in_the_record_copy(registry, tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + HILS.read_bytes())
    st_ = load_station(path, registry)
    assert st_.name == "sim-exp1-hils" and st_.text.encode() == path.read_bytes()


def test_dates_stay_strings():
    assert loads("d: 2001-12-14")["d"] == "2001-12-14"


def test_numbers_that_a_parameter_allows_to_be_infinite():
    assert Param("x", finite=False).coerce(loads("x: .inf")["x"], None, "x") == float("inf")
    with pytest.raises(StationError, match="finite"):
        Param("x").coerce(float("inf"), None, "x")
    with pytest.raises(StationError, match="finite"):
        Param("x", "list").coerce([1.0, float("nan")], None, "x")


@pytest.mark.parametrize("override, message", [
    ("scan.period=0.5 ms", "must be at least 0.001 s"),
    ("scan.period=1 ms", None),
    ("scan.period=10 s", None),
    ("scan.period=10.5 s", "must be at most 10.0 s"),
    ("record.fsync_interval=5 ms", "must be 0 (never) or from 0.01 s to 3600 s"),
    ("record.fsync_interval=0", None),
    ("record.fsync_interval=10 ms", None),
    ("record.fsync_interval=1 h", None),
    ("record.fsync_interval=2 h", "must be 0 (never) or from 0.01 s to 3600 s"),
    ("scan.duration=1e9", "must be at most"),
    ("station.name=../x", "usable in a directory name"),
    ('station.name="a\\nb"', "usable in a directory name"),
    ('record.dir="runs\\x1b"', "control character U+001B"),
    ('blocks.dynamics.loads=["F_vir\\x07"]', "control character U+0007"),
    ("scan.realtime.cpus=[]", "non-empty list of CPU numbers"),
    ("scan.realtime.cpus=[true]", "expected a number, got True"),
    ("scan.realtime.cpus=[0.0]", "non-empty list of CPU numbers"),
    ("devices.testbed.signals.x.y=1", "expected a mapping of port: signal name"),
    ("station.description=" + "x" * (MAX_BYTES + 1), "value too large"),
    ("blocks.dynamics.d.x=1", "blocks.dynamics.d is not a mapping"),
    ("devices.carriage.signals={v_cmd: \"v\\n\"}", "no line breaks"),
])
def test_loose_ends_of_validation(registry, override, message):
    err = refused(HILS, registry, [override])
    if message is None:
        assert err is None
    else:
        assert err is not None and message in str(err), err


@pytest.mark.parametrize("name", ["a b", "a.b", "1x", "a-b", "x\u00e9"])
def test_instance_names_are_identifiers(registry, name):
    err = refused(HILS, registry, [f"blocks.{name}.type=hils.constant_load"] if "." not in name else [])
    if "." in name:  # a dotted --set key cannot make one: from a file
        text = HILS.read_text().replace("  dynamics:", f"  '{name}':")
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "s.yaml"
            path.write_text(text)
            err = refused(path, registry)
    assert err is not None and "an instance name must be an identifier" in str(err)


def test_cpus_are_checked_against_the_machine(registry, monkeypatch):
    monkeypatch.setattr(station_mod, "available_cpus", lambda: frozenset({0, 1, 2, 5}))
    assert refused(HILS, registry, ["scan.realtime.cpus=[0, 5]"]) is None
    err = refused(HILS, registry, ["scan.realtime.cpus=[3, 5, 7]"])
    assert err is not None and "CPU 3, 7 not available" in str(err) and "CPUs 0-2,5" in str(err)


def test_check_runnable(registry):
    sim, hw = load_station(HILS, registry), load_station(HARDWARE, registry)
    check_runnable(sim, "virtual", 10.0)
    check_runnable(hw, "realtime", None)
    check_runnable(sim, "virtual", None, need_duration=False)
    for station, clock, duration, option in [(hw, "virtual", 10.0, "--clock"), (sim, "virtual", None, "--duration"),
                                             (sim, "realtime", float("nan"), "--duration"),
                                             (sim, "realtime", float("inf"), "--duration"),
                                             (sim, "realtime", 0.0, "--duration"),
                                             (sim, "realtime", 1e12, "--duration")]:
        with pytest.raises(UsageError) as info:
            check_runnable(station, clock, duration)
        assert info.value.option == option


# ---- through the real CLI, in a subprocess with an address-space limit ----

def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


_BASE = HILS.read_bytes()
CLI_FILES: dict[str, bytes] = {
    **{k: dict(mutate(_BASE))[k] for k in (
        "period-recursive-alias", "period-recursive-merge", "billion-laughs", "period-deep-flow-seq",
        "period-deep-flow-map", "name-nul-raw", "name-esc-raw", "name-control-escape", "key-control",
        "period-bigint", "period-inf-literal", "period-nan", "period-tag-int-1e3", "period-tag-float-abc",
        "period-tag-python-object", "period-tag-unknown", "period-tag-binary-junk", "period-tag-timestamp-junk",
        "over-8-mib", "name-not-utf8", "utf16-bom", "utf16-le-no-bom", "instance-name-dot", "period-period-1us",
        "cpus-missing", "fsync-1ms", "duplicate-section", "key-mapping")},
    **{k: WHOLE_FILES[k] for k in ("empty", "list", "scalar", "deep-block-mapping", "merge-bomb", "many-nodes")},
}
CLI_SETS: dict[str, list[str]] = {
    "set-bad-yaml": ["--set", "blocks.dynamics.d=[1, "],
    "set-huge-value": ["--set", "blocks.dynamics.d=" + "1" * 120_000],  # Linux takes at most 128 kB an argument
    "set-bigint": ["--set", "blocks.dynamics.d=" + "9" * 5000],
    "set-control-value": ["--set", "station.name=a\x1b[2Jb"],
    "set-control-key": ["--set", "station.na\x07me=x"],
    "set-alias-bomb": ["--set", "station.description=[&a [1,2,3,4,5,6,7,8,9,0], &b [" + ",".join(["*a"] * 50) +
                       "], [" + ",".join(["*b"] * 50) + "]]"],
    "set-through-list": ["--set", "scan.realtime.cpus=[0]", "--set", "scan.realtime.cpus.x=1"],
    "set-through-scalar": ["--set", "blocks.dynamics.d.x=1"],
    "set-virtual-clock-on-hardware": ["--set", "scan.clock=virtual"],
}
CLI_RUNS: dict[str, list[str]] = {
    "run-virtual-clock-on-hardware": ["run", str(HARDWARE), "--clock", "virtual"],
    "run-set-virtual-clock-on-hardware": ["run", str(HARDWARE), "--set", "scan.clock=virtual"],
    "run-duration-nan": ["run", str(HILS), "--duration", "nan"],
    "run-duration-inf": ["run", str(HILS), "--duration", "inf"],
    "run-duration-huge": ["run", str(HILS), "--duration", "1e30"],
    "run-duration-negative": ["run", str(HILS), "--duration=-1"],
    "run-seed-negative": ["run", str(HILS), "--seed=-1"],
    "run-out-control": ["run", str(HILS), "--out", "a\nb"],
    "run-hostile-file": ["run", "FILE"],
}


CLI_SAMPLE = ("billion-laughs", "merge-bomb", "many-nodes", "period-deep-flow-seq", "over-8-mib", "name-esc-raw",
              "set-alias-bomb", "set-huge-value", "run-duration-nan", "run-hostile-file")
"""The CLI cases that run the real ``hilsplc`` command in a subprocess (address space limited): those whose
failure would be a blow-up (memory, nesting, size), one control character, one of each command line."""
CLI_CASES = list(CLI_FILES) + list(CLI_SETS) + list(CLI_RUNS)


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run([HILSPLC, *args], cwd=cwd, capture_output=True, timeout=HANG_GUARD,
                          preexec_fn=_limit_memory)


@pytest.fixture(scope="module")
def cli_jobs(tmp_path_factory) -> tuple[Path, dict[str, list[str]]]:
    """The command line of every CLI case (its files written to a directory of the module): (dir, name -> args)."""
    tmp = tmp_path_factory.mktemp("hostile-cli")
    jobs: dict[str, list[str]] = {}
    for name, data in CLI_FILES.items():
        path = tmp / f"{name}.yaml"
        path.write_bytes(data)
        jobs[name] = ["check", str(path)]
    for name, args in CLI_SETS.items():
        jobs[name] = ["check", str(HARDWARE if "hardware" in name else HILS), *args]
    for name, args in CLI_RUNS.items():
        jobs[name] = [a.replace("FILE", str(tmp / "period-recursive-alias.yaml")) for a in args]
    return tmp, jobs


@pytest.fixture(scope="module")
def sample_results(cli_jobs) -> dict[str, subprocess.CompletedProcess[bytes]]:
    """The :data:`CLI_SAMPLE` cases through the real command, in parallel subprocesses: name -> result."""
    tmp, jobs = cli_jobs
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {name: pool.submit(_cli, jobs[name], tmp) for name in CLI_SAMPLE}
        return {name: f.result() for name, f in futures.items()}


def test_the_cli_sample_names_real_cases():
    assert set(CLI_SAMPLE) <= set(CLI_CASES) and len(set(CLI_SAMPLE)) == len(CLI_SAMPLE)
    assert {n for n in CLI_SAMPLE if n in CLI_SETS} and {n for n in CLI_SAMPLE if n in CLI_RUNS}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in CLI_SAMPLE else n for n in CLI_CASES])
def test_cli_refuses_with_one_line_and_exit_2(request, cli_jobs, capsys, name):
    tmp, jobs = cli_jobs
    if name in CLI_SAMPLE:
        result = request.getfixturevalue("sample_results")[name]
        returncode, err = result.returncode, result.stderr.decode("utf-8", "replace")
    else:
        from hilsplc import cli
        returncode = cli.main(jobs[name])
        err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert returncode == 2, (returncode, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("hilsplc: error: "), err
    assert not any(ord(c) < 32 for c in lines[0]), lines[0]
    if name in CLI_FILES:
        assert lines[0].startswith(f"hilsplc: error: {jobs[name][1]}"), lines[0]
    elif name in CLI_SETS:
        assert lines[0].startswith("hilsplc: error: --set ") or "scan.clock: " in lines[0], lines[0]


@pytest.mark.parametrize("text, tag", [("a: !!set {x, y}", "!!set"), ("a: !!omap [x: 1]", "!!omap"),
                                       ("a: !!python/object:os.system {}", "!!python/object:os.system"),
                                       ("a: !!binary aGk=", "!!binary"), ("a: !!timestamp 2001-12-14", "!!timestamp"),
                                       ("a: !local [1]", "!local")])
def test_only_the_plain_tags_are_allowed(text, tag):
    with pytest.raises(StationError, match=f"tag {re.escape(tag)} is not allowed") as info:
        loads(text, "x.yaml")
    assert str(info.value).startswith("x.yaml:1:4: ")
