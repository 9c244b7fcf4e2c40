"""Timing helpers of zoomdet_mm.apis.cost."""
from types import SimpleNamespace

import pytest
from zoomdet_mm.apis import (allocator_settings, paired_ratio_quartiles,
                             round_robin_samples, time_round_robin)
from zoomdet_mm.apis import cost
from zoomdet_mm.apis.cost import ALLOCATOR_VARIABLES


def test_allocator_settings_are_the_allocator_variables_set(monkeypatch):
    for name in ALLOCATOR_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert allocator_settings() == {}  # glibc's defaults
    monkeypatch.setenv('MALLOC_MMAP_THRESHOLD_', '4294967296')
    monkeypatch.setenv('LD_PRELOAD', '/usr/lib/libjemalloc.so.2')
    monkeypatch.setenv('OMP_NUM_THREADS', '1')  # not the allocator's
    assert allocator_settings() == {
        'MALLOC_MMAP_THRESHOLD_': '4294967296',
        'LD_PRELOAD': '/usr/lib/libjemalloc.so.2'}


# ----------------------------------------------------------------------
# the alternating timer, on a fake clock
# ----------------------------------------------------------------------
class FakeMachine:
    """A clock that only moves when a step runs: step ``name``'s ``k``-th
    call (warm-up included) takes ``durations[name](k)`` seconds. Records
    the order of the calls. Stands in for ``cost``'s ``time`` module (the
    timer reads ``time.perf_counter``), so nothing else sees it."""

    def __init__(self, durations, monkeypatch):
        self.now = 0.0
        self.calls = []
        self.durations = durations
        monkeypatch.setattr(cost, 'time',
                            SimpleNamespace(perf_counter=self.clock))

    def clock(self) -> float:
        return self.now

    def step(self, name: str):
        def run():
            self.now += self.durations[name](
                sum(c == name for c in self.calls))
            self.calls.append(name)
        return run

    def steps(self):
        return {name: self.step(name) for name in self.durations}


def test_round_robin_flips_the_order_and_leaves_warmup_untimed(monkeypatch):
    # each call of A takes 1 s more than the last (a warm-up effect),
    # each of B 10 s
    machine = FakeMachine({'A': lambda k: 1.0 + k, 'B': lambda k: 10.0},
                          monkeypatch)
    samples = round_robin_samples(machine.steps(), repeat=3, warmup=2)
    # two untimed calls of each, then A B, B A, A B
    assert machine.calls == ['A', 'A', 'B', 'B',
                             'A', 'B', 'B', 'A', 'A', 'B']
    assert samples == {'A': [3.0, 4.0, 5.0], 'B': [10.0, 10.0, 10.0]}


def test_round_robin_medians_and_a_single_round(monkeypatch):
    machine = FakeMachine({'A': lambda k: [9.0, 2.0, 7.0, 3.0][k],
                           'B': lambda k: 0.5}, monkeypatch)
    medians = time_round_robin(machine.steps(), repeat=3, warmup=1)
    assert medians == {'A': 3.0, 'B': 0.5}  # median of 2, 7, 3
    one = FakeMachine({'A': lambda k: 2.0, 'B': lambda k: 5.0}, monkeypatch)
    samples = round_robin_samples(one.steps(), repeat=1, warmup=0)
    assert one.calls == ['A', 'B'] and samples == {'A': [2.0], 'B': [5.0]}
    assert paired_ratio_quartiles(samples['B'], samples['A']) == [2.5] * 3


def test_paired_ratio_quartiles_pair_the_rounds():
    """Each round's ratio, then its quartiles (inclusive): a drift that
    slows both steps of a round alike leaves the ratio alone."""
    numerator = [2.0, 20.0, 6.0, 8.0, 50.0]
    denominator = [1.0, 10.0, 2.0, 2.0, 10.0]   # ratios 2, 2, 3, 4, 5
    assert paired_ratio_quartiles(numerator, denominator) == [2.0, 3.0, 4.0]
    # the medians of the two series alone would give 8 / 2 = 4
    assert paired_ratio_quartiles([1.0, 10.0], [10.0, 1.0]) == \
        pytest.approx([2.575, 5.05, 7.525])
