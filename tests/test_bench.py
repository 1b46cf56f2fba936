"""The benchmark's measurement: repeated timings keep the least, and a worker's options
reach it (the speeds themselves are measured by ``python -m drinsgen.bench``, not here)."""

import json
import time

import pytest
import torch

from drinsgen import bench


def test_timed_keeps_the_least_of_the_repeats():
    """A busy machine only ever adds time: of a slow and a fast run, the fast one is the
    measurement, and each repeat gets a fresh run from ``prepare``."""
    naps = iter([0.05, 0.0, 0.05])
    prepared = []

    def prepare():
        nap = next(naps)
        prepared.append(nap)
        return lambda: time.sleep(nap)
    t = bench._timed(prepare, 3)
    assert prepared == [0.05, 0.0, 0.05]
    assert len(t["seconds_all"]) == 3
    assert t["seconds"] == min(t["seconds_all"]) < 0.05 <= max(t["seconds_all"])
    assert t["cpu_seconds"] < 0.05  # sleeping costs no processor time


def test_worker_repeats_on_the_threads_asked(capsys, monkeypatch):
    from drinsgen import backend
    threads = torch.get_num_threads()
    monkeypatch.setattr(backend, "_kernel_threads", None)  # restored after the test
    try:
        assert bench.main(["--worker", "filter", "4", "float64", "20", "--repeats", "2",
                           "--threads", "1"]) == 0
        assert torch.get_num_threads() == 1 and backend.kernel_threads() == 1
    finally:
        torch.set_num_threads(threads)
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(r["seconds_all"]) == 2 and r["seconds"] == min(r["seconds_all"])
    assert r["rate"] == pytest.approx(4 * 20 / r["seconds"])


def test_bad_options_are_refused_before_any_work(capsys):
    with pytest.raises(SystemExit):
        bench.main(["--forms", "--repeats", "0"])
    assert "--repeats must be >= 1 (got 0)" in capsys.readouterr().err
