"""``scara figures``: the five PNGs, its errors, and the dominant period of the amplitude sweep."""

import math
import secrets
import sys

import numpy as np
import pytest

from sim_backend.physics.robots import PAPER_TOOTH_SPAN_COUNTS, ROBOT1
from tools.cli import main
from tools.studies import figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_command_writes_the_five_pngs(tmp_path, capsys):
    out = tmp_path / "new" / "figs"  # created, parents too
    assert main(["figures", str(out), "--positions", "8"]) == 0
    printed = capsys.readouterr().out
    for name in figures.FILES.values():
        path = out / name
        assert path.is_file(), name
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
        assert str(path) in printed
    assert "dominant period" in printed


def test_outdir_that_is_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("not a directory")
    assert main(["figures", str(target), "--positions", "8"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "not a directory" in err and str(target) in err


def test_positions_out_of_range_is_exit_2(tmp_path, capsys):
    assert main(["figures", str(tmp_path), "--positions", "2"]) == 2
    assert "--positions" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written before the check


def test_default_sweep_is_24_counts_apart_around_the_test_station():
    stops = figures.sweep_stops(ROBOT1)
    assert len(stops) == figures.DEFAULT_POSITIONS == 64
    assert set(np.diff(stops)) == {figures.DEFAULT_STEP_COUNTS}
    span_periods = (stops[-1] - stops[0]) / PAPER_TOOTH_SPAN_COUNTS
    assert 2.5 < span_periods < 2.8


@pytest.mark.parametrize("period", [430.0, PAPER_TOOTH_SPAN_COUNTS, 700.0])
@pytest.mark.parametrize("phase", [0.0, 1.1, 2.5, 4.0])
def test_dominant_period_of_a_sampled_sinusoid(period, phase):
    # Sampled like the default sweep: 64 stops 24 counts apart, about 2.6 periods of 571.
    stops = figures.sweep_stops(ROBOT1)
    x = np.asarray(stops, dtype=float)
    amps = 0.25 + 0.012 * np.sin(2 * math.pi * x / period + phase)
    assert figures.dominant_period_counts(stops, amps) == pytest.approx(period, rel=0.01)


def _noisy_sweep_error(seed: int) -> float:
    """Relative error of ``dominant_period_counts`` on the default sweep's stops: a trend, the
    tooth span's sinusoid, its second harmonic (a third of it) and noise drawn from ``seed``."""
    stops = figures.sweep_stops(ROBOT1)
    x = np.asarray(stops, dtype=float)
    rng = np.random.default_rng(seed)
    ph = 2 * math.pi * x / PAPER_TOOTH_SPAN_COUNTS
    amps = (
        0.25
        - 1.3e-5 * (x - x.mean())
        + 0.012 * np.sin(ph + 0.4)
        + 0.004 * np.sin(2 * ph + 1.0)
        + rng.normal(0.0, 0.002, x.size)
    )
    return figures.dominant_period_counts(stops, amps) / PAPER_TOOTH_SPAN_COUNTS - 1.0


#: Fresh draws per run, and how many may miss the 2 % target.  The one-sinusoid fit is biased by
#: the harmonic: +1.11 % without noise; with it, over 3782 fresh draws, mean +1.13 %, sd 0.69 %,
#: max 3.49 %, and 10.5 % miss 2 % (`PYTHONPATH=. python tests/test_figures.py 2000` prints these
#: figures).  P(11 or more of 30 miss) is 1.4e-4 at 10.5 %, 3.2e-4 at its 95 % upper bound 11.5 %;
#: the median (sd 0.16 %) and the 5 % bound are over 5 sd away.  (Seed 3, once fixed here, gave
#: +0.38 %.)
NOISY_DRAWS, NOISY_MISSES_ALLOWED = 30, 10


def test_dominant_period_with_a_trend_a_harmonic_and_noise():
    seeds = [secrets.randbits(32) for _ in range(NOISY_DRAWS)]
    err = np.array([_noisy_sweep_error(s) for s in seeds])
    why = f"seeds {seeds}: relative errors {np.round(100 * err, 2).tolist()} %"
    assert np.all(np.abs(err) < 0.05), why  # never another peak (a harmonic is 50 % off)
    assert abs(float(np.median(err))) < 0.02, why
    assert int(np.sum(np.abs(err) > 0.02)) <= NOISY_MISSES_ALLOWED, why


def test_dominant_period_rejects_unequal_spacing():
    with pytest.raises(ValueError, match="equally spaced"):
        figures.dominant_period_counts([0, 24, 48, 80, 96], [1.0, 2.0, 1.0, 2.0, 1.0])


@pytest.fixture(scope="module")
def fine_sweep():
    """The default fine sweep of robot1 (preset original), tooth engagement on and off."""
    stops = figures.sweep_stops(ROBOT1)
    on = figures.amplitude_sweep(ROBOT1, "original", stops, workers=2)
    off = figures.amplitude_sweep(ROBOT1.with_effects(tooth_strength_nm=0.0), "original", stops, workers=2)
    return stops, on, off


@pytest.mark.slow
def test_simulated_sweep_period_is_the_tooth_span_within_3_percent(fine_sweep):
    stops, on, _ = fine_sweep
    period = figures.dominant_period_counts(stops, on)
    assert period == pytest.approx(PAPER_TOOTH_SPAN_COUNTS, rel=0.03)


def test_simulated_sweep_cycle_is_the_tooth_effect(fine_sweep):
    """With the ripple on, a cycle near the tooth span dominates; with it off, it is not there."""
    stops, on, off = fine_sweep
    period = figures.dominant_period_counts(stops, on)
    assert period == pytest.approx(PAPER_TOOTH_SPAN_COUNTS, rel=0.05)
    f = 1.0 / period
    spec_on = figures.position_spectrum(stops, on)
    spec_off = figures.position_spectrum(stops, off)
    at_on = np.interp(f, spec_on.freq_per_count, spec_on.amplitude_mm)
    at_off = np.interp(f, spec_off.freq_per_count, spec_off.amplitude_mm)
    assert at_on > 5.0 * at_off


@pytest.mark.slow
def test_an_unknown_tooth_period_is_found_not_fed_in():
    """The robot's period is drawn by a seed and never given to the analysis: the sweep finds it."""
    hidden = figures.hidden_period(3)
    assert figures.UNKNOWN_PERIOD_RANGE[0] <= hidden <= figures.UNKNOWN_PERIOD_RANGE[1]
    assert abs(hidden - PAPER_TOOTH_SPAN_COUNTS) > 30  # not the paper's (else this tests nothing)
    robot = ROBOT1.with_effects(tooth_period_counts=hidden)
    stops = figures.sweep_stops(robot, 48, 32)
    on = figures.amplitude_sweep(robot, "original", stops, workers=2)
    assert figures.dominant_period_counts(stops, on) == pytest.approx(hidden, rel=0.05)


if __name__ == "__main__":  # the rate behind NOISY_MISSES_ALLOWED, over fresh draws
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    e = np.array([_noisy_sweep_error(secrets.randbits(32)) for _ in range(n)])
    miss = int(np.sum(np.abs(e) > 0.02))
    print(
        f"{n} draws: mean {100 * e.mean():+.2f} %, sd {100 * e.std():.2f} %, max |error| "
        f"{100 * np.abs(e).max():.2f} %, {miss} miss 2 % ({100 * miss / n:.1f} %)"
    )
