"""The torque chain over many realisations of the two test benches, beside an ideal reading.

The torsional line is a noise-driven resonance, so one run's median error is itself a random
number (bench B's own seed misses its targets: tests/test_torque_chain.py). Here each test
bench's scenario runs with 40 other seeds (4000-4039, used nowhere else): over them the targets
of issue 4 must hold as medians, and the chain must come close to the ideal reading of
benchmarks/frequency_limit.py, which is given the noise-free twist and the true frequency and
uses the chain's memory (``frequency_s``).
"""

import numpy as np
import pytest

from benchmarks.frequency_limit import CHAIN_MEMORY, MEMORIES, meets, score

SEEDS = list(range(4000, 4040))
MEMORY = MEMORIES.index(CHAIN_MEMORY)  # the ideal reading with the tracker's frequency_s


@pytest.fixture(scope="module", params=["a", "b"])
def scored(request):
    return score(request.param, SEEDS)


def test_targets_hold_over_realisations(scored):
    chain, _ = scored
    f, ramp, stiffness, torque = np.median(chain, axis=0)
    assert f < 0.01 and ramp < 0.01, (f, ramp)
    assert stiffness < 0.02 and torque < 0.02, (stiffness, torque)


def test_chain_comes_close_to_the_ideal_reading(scored):
    chain, ideal = scored
    ideal = ideal[:, MEMORY]
    gap = np.median(chain[:, 0]) - np.median(ideal[:, 0])
    assert gap < 0.0015, gap  # median |error| after 0.5 s within 0.15 points of the ideal's
    met_chain, met_ideal = sum(map(meets, chain)), sum(map(meets, ideal))
    assert met_chain >= met_ideal - 0.15 * len(SEEDS), (met_chain, met_ideal)
