"""Worker thread count: OMP_NUM_THREADS wins (a shared box), else the cores split between workers."""
import os

from synth.runner import _threads_per_worker


def test_threads_follow_omp_num_threads(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert _threads_per_worker(1) == 1 and _threads_per_worker(4) == 1
    monkeypatch.delenv("OMP_NUM_THREADS")
    n = os.cpu_count() or 1
    assert _threads_per_worker(1) == n
    assert _threads_per_worker(2 * n) == 1


def test_workers_run_torch_deterministically():
    """With 2 threads some CPU kernels summed in a varying order and the same seed gave motions
    2-3 mm apart; every sequence worker (and the in-process path) turns deterministic kernels on."""
    import torch

    from synth.runner import _worker_init

    before = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    try:
        _worker_init(1)
        assert torch.are_deterministic_algorithms_enabled() and torch.get_num_threads() == 1
    finally:
        torch.use_deterministic_algorithms(before[0])
        torch.set_num_threads(before[1])


def test_a_one_group_run_computes_with_the_threads_of_the_configured_workers(monkeypatch):
    """torch's results depend on the thread count: `--only` (one group, in process) must compute as
    each of the whole run's workers did, not with all the cores."""
    import synth.runner as runner
    from synth.config import GenerateConfig

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(runner, "cpu_cores", lambda: 8)
    seen = []
    monkeypatch.setattr(runner, "_worker_init", lambda threads: seen.append(threads))
    monkeypatch.setattr(runner, "run_group", lambda cfg, g, idx: [{"id": g}])
    for workers, want in ((4, 2), (8, 1), (1, 8)):
        cfg = GenerateConfig(workers=workers)
        assert list(runner._executor(cfg, [(0, [0])])) == [[{"id": 0}]]
        assert seen[-1] == want, (workers, seen)
