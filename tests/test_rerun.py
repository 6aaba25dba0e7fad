"""Whole-stage re-runs (``lander verify --full``) and the machine facts that decide whether
two machines agree bit for bit."""

import numpy as np
import pandas as pd

from lander import artifacts
from lander.book.report.provenance import kernels_text, libraries_text
from lander.pipeline import rerun


def test_hardware_names_the_kernels():
    hw = artifacts.hardware()
    assert set(hw["cpu_flags"]) <= set(artifacts.KERNEL_FLAGS)
    assert "torch_cpu_capability" in hw and isinstance(hw["libraries"], list)
    assert any(lib.get("internal_api") == "openblas" for lib in hw["libraries"])
    assert kernels_text(hw).startswith("; flags ")
    assert kernels_text({"cpu": "old record"}) == ""  # written before #31


def test_cpu_slug_names_the_widest_vector_set():
    assert rerun.cpu_slug({"cpu": "AMD EPYC", "cpu_flags": ["avx", "avx2", "avx512f"]}) == (
        "amd-epyc-avx512"
    )
    assert rerun.cpu_slug(
        {"cpu": "Intel(R) Xeon(R) Processor", "cpu_flags": ["avx2", "amx_tile"]}
    ) == ("intel-r-xeon-r-processor-amx")
    assert rerun.cpu_slug({"cpu": "x", "cpu_flags": []}) == "x-generic"


def test_libraries_text():
    libs = [
        {"internal_api": "openblas", "version": "0.3.30", "architecture": "Haswell",
         "threading_layer": "pthreads"},
        {"internal_api": "openmp", "prefix": "libgomp"},
    ]  # fmt: skip
    assert libraries_text(libs) == "openblas 0.3.30 (core Haswell, pthreads); openmp libgomp"


def test_compare_records_finds_each_differing_episode():
    rng = np.random.default_rng(0)
    a = pd.DataFrame(
        {
            "agent": ["pretrained"] * 4,
            "episode": [0, 1, 2, 3],
            "fuel_used": rng.normal(400, 10, 4),
            "end_reason": ["landed"] * 4,
        }
    )
    b = a.copy()
    b.loc[2, "fuel_used"] += 1e-9
    b.loc[3, "end_reason"] = "crashed"
    out = rerun.compare_records(a, b)
    assert out["rows"] == 4 and out["identical"] == 2
    first, second = out["differing"]
    assert first["episode"] == 2 and first["columns"] == ["fuel_used"]
    assert 0 < first["abs_difference"]["fuel_used"] < 1e-8
    assert second["episode"] == 3 and second["columns"] == ["end_reason"]
    assert rerun.compare_records(a, b.iloc[:3])["identical"] == 0  # shapes differ


def test_a_full_rerun_of_the_smoke_evaluate_stage_is_identical_here(smoke_data, tmp_path):
    from lander.book.chapters.ch13_reproducing import verdict_moves

    rec = rerun.full_rerun(smoke_data, "evaluate", scratch=tmp_path, report=verdict_moves)
    assert rec["rows"] > 0 and rec["identical"] == rec["rows"]
    # identical records move no claim; the gap stage (it reads evaluate) and the bellman
    # stage (it reads gap) are read as shipped
    assert rec["verdicts"]["claims"] > 100 and rec["verdicts"]["moved"] == []
    assert rec["verdicts"]["read_as_shipped"] == ["gap", "bellman"]
    assert rec["hardware"]["cpu_flags"] == artifacts.hardware()["cpu_flags"]
    # identical records, identical digest; one changed value, another digest
    shipped = artifacts.load_records(artifacts.stage_dir("smoke", "evaluate") / "episodes.npz")
    assert rec["files"]["episodes.npz"]["rerun_digest"] == rerun.records_digest(shipped)
    moved = shipped.copy()
    moved.loc[0, "fuel_used"] = np.nextafter(moved.loc[0, "fuel_used"], np.inf)
    assert rerun.records_digest(moved) != rerun.records_digest(shipped)


def _record(flags, capability, differing, digest=None):
    files = {"episodes.npz": {"rows": 10, "identical": 10 - len(differing), "differing": differing}}
    if digest is not None:
        files["episodes.npz"]["rerun_digest"] = digest
    hw = {
        "cpu": "AMD EPYC",
        "cpu_flags": flags,
        "torch_cpu_capability": capability,
        "libraries": [{"internal_api": "openblas", "architecture": "Haswell"}],
    }
    return {
        "stage": "evaluate",
        "preset": "smoke",
        "hardware": hw,
        "shipped_hardware": {"cpu": "Intel(R) Xeon(R) Processor"},
        "rows": 10,
        "identical": 10 - len(differing),
        "files": files,
    }


def test_kernel_agreement_tells_the_shipped_machine_from_the_rerun_kernels(tmp_path):
    from lander.book.chapters.ch13_reproducing import kernel_agreement
    from lander.config import load_config

    cfg = load_config("smoke")
    folder = artifacts.stage_dir("smoke", rerun.RERUNS, tmp_path)
    folder.mkdir(parents=True)
    one = [{"agent": "pretrained", "episode": 3, "abs_difference": {"fuel_used": 0.5}}]
    avx2 = _record(["avx", "avx2"], "AVX2", one)
    avx512 = _record(["avx", "avx2", "avx512f"], "AVX512", one)

    def write(*records):
        for f in folder.iterdir():
            f.unlink()
        for i, r in enumerate(records):
            artifacts.save_json(folder / f"evaluate-{i}.json", r)
        return kernel_agreement([cfg], tmp_path)

    assert write(avx2) == []  # one CPU kind: nothing to compare
    (text,) = write(avx2, avx512)
    assert "same 1 records by the same amounts" in text and "Intel(R) Xeon(R)" in text
    assert "torch CPU capability AVX2 and AVX512" in text and "moved none" in text
    other = [{**one[0], "abs_difference": {"fuel_used": 0.25}}]
    (text,) = write(avx2, _record(["avx", "avx2", "avx512f"], "AVX512", other))
    assert "disagree" in text
    same = [_record(["avx", "avx2"], "AVX2", [], "d1"), _record(["avx512f"], "AVX512", [], "d1")]
    assert "same digest" in write(*same)[0]
    same[1]["files"]["episodes.npz"]["rerun_digest"] = "d2"
    assert "disagree" in write(*same)[0]
