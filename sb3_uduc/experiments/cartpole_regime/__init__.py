"""The cart-pole regime study: where UDUC's members spread, do they buy Robust-AUC? (paper Fig. 6 and 7).

The spread study (:mod:`sb3_uduc.experiments.cartpole_spread`) found UDUC's members far apart from NLL's only
when the members' noise std σ is large (0.1) and the model trains long (200 epochs per update). This study
runs the *evaluation* there: every method of :data:`~sb3_uduc.experiments.cartpole.METHODS` is trained with
Algorithm 2 and tested on the pole-mass and pole-length grids for every σ × epochs regime, over several
seeds, and the Fig. 7 ablations (1/τ, B, self-regularization) run in one chosen regime::

    python -m sb3_uduc cartpole-regime --out results/cartpole_regime       # a few hours on 2 cores
    python -m sb3_uduc cartpole-regime --quick --out /tmp/regime            # smoke test, ~1 min
    python -m sb3_uduc cartpole-regime --report-only --out docs/results/cartpole_regime

σ is the members' std (their Gaussian likelihood, the UDUC negatives and the planner's particles: the
``model_noise_std`` of :class:`~sb3_uduc.experiments.cartpole.StudyConfig`). The task's own process noise
stays at its default 0.01 in every regime: at 0.03 the nominal pole already falls in 2 of 3 episodes with any
model and at 0.1 every controller falls within 7 steps (RESULTS.md, cart-pole), so a Robust-AUC there would
measure nothing. ``single`` and ``uniform`` are not trained; they depend on σ (through the planner) but not on
the epochs, so they are evaluated once per σ.

Every finished training or evaluation cell is appended to ``cells.jsonl`` at once (a finished model is
evaluated before the next model trains), so a killed run resumes where it stopped; the tables and figures
(:mod:`sb3_uduc.experiments.cartpole_regime.report`) are recomputed from that file alone.
"""

from sb3_uduc.experiments.cartpole_regime.config import RegimeStudyConfig, regime_key

__all__ = ["RegimeStudyConfig", "regime_key"]
