"""The work budget (issue 7 §3): the size of a command's work, checked before any work starts.

Work is counted in robot-steps, one robot simulated for one control period Δt: a lap's samples
(set by the path's length, timing.v_max, timing.dt and, for the profile law, timing.a_max,
omega_max and the wheel limit) times the robot-laps the command simulates (laps, controllers,
seeds, bench --runs). `reproduce` and `track` keep every step of every run, about
BYTES_PER_STEP bytes each (measured, docs/reliability.md). The top-level configuration key
`budget` raises the limit.
"""

from __future__ import annotations

import math

from nnpid.failures import BadInput

BUDGET = 2e7  # robot-steps: 230x the paper's `reproduce`, 3x the standard bench
BYTES_PER_STEP = 150  # memory `reproduce` keeps per robot-step (measured: Δt = 0.1 s and 0.02 s)


def over_budget(steps: float, budget: float, what: str, kept: bool = True) -> BadInput:
    """The one-line refusal of `steps` robot-steps over `budget`; `what` says where from,
    `kept`: whether every step is kept in memory (reproduce, track) or not (bench)."""
    if not math.isfinite(steps):
        return BadInput(f"work budget: {what}: the work never ends")
    digits = 10.0 ** (math.floor(math.log10(steps)) - 1)
    need = math.ceil(steps / digits) * digits  # rounded up to two significant digits
    memory = f" (~{steps * BYTES_PER_STEP / 1e9:.3g} GB)" if kept else ""
    return BadInput(
        f"work budget: {what} = {steps:.3g} robot-steps{memory}, more than budget = "
        f"{budget:.3g}; to run it anyway, set budget = {need:.2g} at the top of the --config file"
    )
