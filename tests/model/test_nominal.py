"""The nominal model's chunks: the first hours kept for another model of the same motion."""

from dataclasses import replace

import torch
from conftest import run_config

import drinsgen.model.nominal as nominal
from drinsgen.model.faults import FaultScenario
from drinsgen.model.nominal import KEPT_HORIZON_S, NominalModel


def _bits(t):
    return t.view(torch.int64)


def test_a_model_of_the_same_motion_reads_the_kept_chunks_with_the_same_bits():
    """Λ's calibration and the unseen-sum check make their own models (shorter, fault-free):
    their chunks are the run's, bit for bit (−0 included), new tensors at every call, and the
    bits of a chunk formed anew; a chunk that starts beyond the horizon, or a model of
    another motion, is formed again."""
    sc = run_config("benchmark=realistic", "split=val", "size=mini").scenario
    nominal._KEPT.clear()
    run = NominalModel(sc)
    first, late = run.chunk(0, 300), run.chunk(int(KEPT_HORIZON_S), 300)
    assert len(nominal._KEPT) == 1
    calibration = NominalModel(replace(sc, duration_s=3 * 3600.0, faults=FaultScenario()))
    again = calibration.chunk(0, 300)
    assert len(nominal._KEPT) == 1  # read, not formed again
    assert torch.equal(_bits(again.phi), _bits(first.phi)) and torch.equal(again.t_s, first.t_s)
    assert again.phi is not first.phi
    again.phi.zero_()  # a caller's tensor is its own
    assert torch.equal(_bits(calibration.chunk(0, 300).phi), _bits(first.phi))
    kept = dict(nominal._KEPT)
    nominal._KEPT.clear()
    assert torch.equal(_bits(NominalModel(sc).chunk(0, 300).phi), _bits(first.phi))  # formed again
    nominal._KEPT.clear()
    nominal._KEPT.update(kept)
    calibration.chunk(int(KEPT_HORIZON_S), 300)
    assert len(nominal._KEPT) == 1  # beyond the horizon: not kept
    assert torch.equal(_bits(calibration.chunk(int(KEPT_HORIZON_S), 300).phi), _bits(late.phi))
    moored = NominalModel(run_config("benchmark=paper", "split=val", "size=mini").scenario)
    assert not torch.equal(moored.chunk(0, 300).phi, first.phi)
    assert len(nominal._KEPT) == 2
