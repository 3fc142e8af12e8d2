"""Sweeps go to the workers in batches: every job once, in order, sizes within one."""

import pytest

from softtip_pin.sim.scenario import PAPER
from softtip_pin.studies.sweep import batches, run_batch, stability_map_jobs


@pytest.mark.parametrize("n_jobs, workers", [(42, 2), (5, 2), (1, 4), (168, 2), (7, 1)])
def test_batches_cover_every_job_once_in_order(n_jobs, workers):
    jobs = list(range(n_jobs))
    bs = batches(jobs, workers)
    assert [j for b in bs for j in b] == jobs
    sizes = [len(b) for b in bs]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert len(bs) == min(n_jobs, 4 * workers)


def test_run_batch_is_run_job_in_turn():
    jobs = stability_map_jobs(PAPER.with_(duration=0.05), [0.0, 1.0], [1.0])
    rows = run_batch(jobs)
    assert [r["label"] for r in rows] == [j.label for j in jobs]
