"""fit-batch: local processes and a real dask LocalCluster; failures recorded, reruns skip finished scans."""
import json
import shutil
import subprocess
import sys

import pytest


def cli(*args):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    d = tmp_path_factory.mktemp("scans")
    r = cli("synth", "--count", 1, "--out", d, "--seed", 11, "--holes")
    assert r.returncode == 0, r.stderr
    (d / "broken.ply").write_text("this is not a mesh")
    shutil.copy(d / "scan_000.landmarks.json", d / "broken.landmarks.json")
    return d


def test_fit_batch_with_processes(scans, tmp_path):
    out = tmp_path / "fits"
    r = cli("fit-batch", scans, "--out", out, "--workers", 2)
    assert r.returncode == 2 and "1 of 2 scans failed" in r.stderr, r.stderr      # the good one is written
    assert (out / "scan_000" / "registered.ply").is_file() and (out / "scan_000" / "joints.json").is_file()
    failures = json.loads((out / "failures.json").read_text())
    assert [f["scan"].endswith("broken.ply") for f in failures] == [True]
    assert "cannot read" in failures[0]["reason"]
    assert not (out / "broken").exists()
    # a rerun skips what is done and tries the failed scan again
    r = cli("fit-batch", scans, "--out", out, "--workers", 1)
    assert r.returncode == 2 and "1 already done" in r.stdout and "1 of 1 scans failed" in r.stderr
    ev = cli("evaluate", out / "scan_000", scans / "scan_000.truth.json")
    assert ev.returncode == 0 and "landmark error" in ev.stdout


def test_fit_batch_on_a_dask_cluster(scans, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    only = tmp_path / "one"
    only.mkdir()
    for name in ("scan_000.ply", "scan_000.landmarks.json"):
        shutil.copy(scans / name, only / name)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        r = cli("fit-batch", only, "--out", tmp_path / "fits", "--scheduler", c.scheduler_address)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "fits" / "scan_000" / "registered.ply").is_file()
    assert json.loads((tmp_path / "fits" / "failures.json").read_text()) == []
