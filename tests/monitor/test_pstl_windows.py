"""The offline sliding window against a plain loop, for every width around the block edges."""

import numpy as np

from pomsrl.monitor.windows import delay, sliding


def test_sliding_matches_a_loop_for_all_widths():
    rng = np.random.default_rng(0)
    for n in (0, 1, 2, 7, 16, 33):
        x = np.round(rng.normal(size=n), 1)
        for width in range(1, n + 3):
            for reduce, python in ((np.maximum, max), (np.minimum, min)):
                expected = [python(x[max(0, t - width + 1) : t + 1]) for t in range(n)]
                assert sliding(x, width, reduce).tolist() == expected, (n, width)


def test_delay_fills_the_start():
    x = np.arange(5.0)
    assert delay(x, 2, -np.inf).tolist() == [-np.inf, -np.inf, 0, 1, 2]
    assert delay(x, 9, np.inf).tolist() == [np.inf] * 5
    assert delay(x, 0, 0.0) is x
