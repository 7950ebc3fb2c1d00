"""``toolkit verify``: closed-loop Monte Carlo of every runtime of a controller on the bundled rig.

The paper's evidence is Fig. 8, Fig. 9 and "generally needs no more than six pulses" (section
4.4); ours is thousands of simulated episodes through the exact code that will run on the robot,
held against the guarantee the design printed (Theorem 2.1, Corollary 2.1). Each episode: a
random start, a target within ±``targets`` counts, then one pulse per pulse period computed by
the runtime under test, applied to the rig (``toolkit.sim.run_episodes``, the loop of eq. (6));
it ends inside the deadzone or after the episode cap: the table's ``max_pulses`` plus the
coarse approach to the range, and at least ``MAX_EPISODE_PULSES`` (:func:`episode_cap`).

Every runtime sees the same starts, targets and sub-count positions (the same seeds), so equal
pulses give equal episodes; the pulse sequences of every episode are compared between runtimes,
and every runtime is also compared with the reference on every integer error around the range.
The conventional baseline (``toolkit.sim.pid``) and the peer pulse controllers
(``toolkit.sim.peers``) run on the same rig, starts and targets.
:func:`check_agreement` (``verify --agreement-only``) runs only the comparison with the
reference, with no verdict on the table, for a rig that is not the table's.

The modules: :mod:`toolkit.verify.run` (the steps of a run: inputs, rigs, runtimes, PID),
:mod:`toolkit.verify.verification` (the results), :mod:`toolkit.verify.runtimes` (the reference
and the exports, opened from their folders), :mod:`toolkit.verify.episodes` (the episodes and
their figures), :mod:`toolkit.verify.peers` (the peer controllers beside the table and the figures
every controller is compared by), :mod:`toolkit.verify.compare` (controllers side by side).
"""

from __future__ import annotations

from toolkit._stage import callable_as
from toolkit.verify.episodes import RigGroup, draw_episodes, episode_figures
from toolkit.verify.peers import BASELINES, PeerRun, parse_baselines
from toolkit.verify.run import (
    MAX_EPISODE_PULSES,
    PERTURBED_RIGS,
    check_agreement,
    check_can_move,
    coarse_approach,
    episode_cap,
    lowest_breakaway,
    verify,
)
from toolkit.verify.runtimes import RUNTIMES, open_runtime, parse_runtimes, static_errors
from toolkit.verify.verification import Agreement, EpisodeCap, PidRun, RuntimeRun, Verification

__all__ = [
    "BASELINES",
    "MAX_EPISODE_PULSES",
    "PERTURBED_RIGS",
    "RUNTIMES",
    "Agreement",
    "EpisodeCap",
    "PeerRun",
    "PidRun",
    "RigGroup",
    "RuntimeRun",
    "Verification",
    "check_agreement",
    "check_can_move",
    "coarse_approach",
    "draw_episodes",
    "episode_cap",
    "episode_figures",
    "lowest_breakaway",
    "open_runtime",
    "parse_baselines",
    "parse_runtimes",
    "static_errors",
    "verify",
]

callable_as(__name__, verify)  # toolkit.verify(...) is toolkit.verify.verify(...)
