"""What verify asks of a re-derivation: exact on the record's own kernels, within a few
units in the last place on others (lander.pipeline.kernels)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from lander.pipeline import kernels as kn

AVX2 = kn.Kernels("AVX2", "AVX2", ("Haswell",), "AMD EPYC")
AVX512 = kn.Kernels("AVX512", "AVX512", ("Haswell",), "AMD EPYC")


def _columns(rng):
    return {
        "earned": rng.normal(size=50),
        "q": rng.normal(size=50).astype(np.float32),
        "action": rng.integers(0, 147, size=50),
        "failed": rng.random(50) < 0.5,
    }


def _with(cols, name, values):
    return {**cols, name: values}


def test_a_relative_1e_9_nudge_fails_on_any_kernels():
    cols = _columns(np.random.default_rng(0))
    x = cols["earned"].copy()
    x[7] *= 1 + 1e-9
    for exact in (True, False):
        cmp = kn.compare_columns(cols, _with(cols, "earned", x), exact=exact)
        assert cmp.first_bad is not None and "earned, record 7" in cmp.first_bad
        assert cmp.differ == 1 and cmp.max_ulps > 1e5
        for shipped in (AVX2, AVX512, None):
            ok, msg = kn.judge("check", cmp, shipped, AVX512 if exact else AVX2)
            assert ok is False and "record 7" in msg


def test_a_last_place_difference_passes_on_other_kernels_and_is_reported():
    cols = _columns(np.random.default_rng(1))
    x = cols["earned"].copy()
    x[[3, 9]] = np.nextafter(x[[3, 9]], np.inf)
    q = cols["q"].copy()
    q[0] = np.nextafter(q[0], np.float32(-np.inf))  # one float32 ulp, in float32
    again = _with(_with(cols, "earned", x), "q", q)
    cmp = kn.compare_columns(cols, again, exact=kn.is_exact(AVX2, AVX512))
    assert cmp.first_bad is None and cmp.differ == 3 and cmp.max_ulps == pytest.approx(1.0)
    assert cmp.values == 200
    ok, msg = kn.judge("check", cmp, AVX2, AVX512)
    assert ok is True
    assert "3 of 200 values differ" in msg and "bound 8" in msg
    assert "shipped on AMD EPYC: torch AVX2" in msg and "here AMD EPYC: torch AVX512" in msg
    # on the record's own kernels the same difference fails
    same = kn.compare_columns(cols, again, exact=kn.is_exact(AVX2, AVX2))
    ok, msg = kn.judge("check", same, AVX2, AVX2)
    assert ok is False and "earned, record 3" in msg
    # a record of unknown kernels is compared within the bound, and verify says so
    ok, msg = kn.judge("check", cmp, None, AVX512)
    assert ok is True and "unknown kernels" in msg


def test_discrete_fields_must_be_identical_on_any_kernels():
    cols = _columns(np.random.default_rng(2))
    a = cols["action"].copy()
    a[4] += 1
    cmp = kn.compare_columns(cols, _with(cols, "action", a), exact=False)
    assert cmp.first_bad is not None and cmp.first_bad.startswith("action, record 4")
    f = ~cols["failed"]
    assert kn.compare_columns(cols, _with(cols, "failed", f), exact=False).first_bad
    # NaN only where NaN
    x = cols["earned"].copy()
    x[0] = np.nan
    nan = _with(cols, "earned", x)
    assert kn.compare_columns(nan, nan, exact=True).first_bad is None
    assert kn.compare_columns(cols, nan, exact=False).first_bad is not None


def test_kernels_read_from_hardware_records():
    assert kn.kernels_of(None) is None
    assert kn.kernels_of({"cpu": "AMD EPYC", "cores": 2}) is None  # predates the record
    old = {  # cpu flags and torch, numpy's dispatch not yet recorded
        "cpu": "AMD EPYC",
        "cpu_flags": ["fma", "avx", "avx2"],
        "torch_cpu_capability": "AVX2",
        "libraries": [
            {"internal_api": "openblas", "architecture": "Haswell"},
            {"internal_api": "openblas", "architecture": "Haswell"},
            {"internal_api": "openmp"},
        ],
    }
    k = kn.kernels_of(old)
    assert k.kind() == ("AVX2", "AVX2", ("Haswell",))
    new = {**old, "cpu": "Intel Xeon", "numpy_dispatch": ["X86_V3"]}
    assert kn.kernels_of(new).kind() == k.kind()  # another model of the same kind
    wide = {**old, "numpy_dispatch": ["X86_V3", "X86_V4", "AVX512_ICL"]}
    assert kn.kernels_of(wide).numpy == "AVX512"
    assert kn.kernels_of({**old, "cpu_flags": ["avx2", "avx512f"]}).numpy == "AVX512"
    segs = [
        {"from_episode": 0, "to_episode": 100, "hardware": old},
        {"from_episode": 100, "to_episode": 200, "hardware": wide},
    ]
    assert kn.segment_hardware(segs, 0) is old and kn.segment_hardware(segs, 150) is wide
    assert kn.segment_hardware([{"from_episode": 0, "to_episode": 9}], 0) is None


def test_the_emulated_kind_runs_no_avx512_kernels():
    """verify --kernels avx2's environment switches numpy's and torch's AVX-512 paths off
    on any machine (on one without AVX-512 it is the machine's own kind)."""
    probe = (
        "from lander.pipeline import kernels as k; m = k.this_machine(); print(m.torch, m.numpy)"
    )
    env = {**os.environ, **kn.EMULATE_AVX2, kn.EMULATED_MARK: "avx2"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    torch_level, numpy_level = out.stdout.split()
    assert "512" not in torch_level and numpy_level != "AVX512"


def test_verify_kernels_avx2_says_so_and_skips_where_it_is_the_machines_own_kind(
    monkeypatch, capsys
):
    """On a machine whose own kernels are the emulated kind the second run is not repeated;
    elsewhere the checks run again in a child with the emulating environment."""
    import argparse

    from lander import cli

    own = kn.this_machine()
    seen = []

    def fake_run(cmd, env=None, **kw):
        seen.append((cmd, env))
        out = repr(own.kind()) if "-c" in cmd else ""
        return subprocess.CompletedProcess(cmd, 0, stdout=out, stderr="")

    monkeypatch.setattr(subprocess, "run", fake_run)
    args = argparse.Namespace(kernels="avx2")
    assert cli._verify_emulated(args) == 0
    assert "that kind already" in capsys.readouterr().out and len(seen) == 1
    other = kn.Kernels("AVX2", "AVX2", own.blas)
    own_kind = own.kind()
    monkeypatch.setattr(kn, "this_machine", lambda: kn.Kernels("AVX512", "AVX512", own.blas))
    seen.clear()

    def fake_run_other(cmd, env=None, **kw):
        seen.append((cmd, env))
        out = repr(other.kind()) if "-c" in cmd else ""
        return subprocess.CompletedProcess(cmd, 0, stdout=out, stderr="")

    monkeypatch.setattr(subprocess, "run", fake_run_other)
    monkeypatch.setattr(sys, "argv", ["lander", "verify", "--preset", "smoke", "--kernels", "avx2"])
    assert cli._verify_emulated(args) == 0
    assert "EMULATED" in capsys.readouterr().out and len(seen) == 2
    cmd, env = seen[1]
    assert cmd[-3:] == ["verify", "--preset", "smoke"] and "--kernels" not in cmd
    assert env["ATEN_CPU_CAPABILITY"] == "avx2" and env[kn.EMULATED_MARK] == "avx2"
    assert own_kind == own.kind()
