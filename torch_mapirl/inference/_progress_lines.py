"""Progress of a sampler off a terminal: one line every few seconds, with an estimated time left.

Pyro's progress bar needs a terminal; in a log file, a CI job or a notebook's captured output it
shows nothing, and a 6-minute run looks hung. With ``progress="lines"`` (the default off a
terminal) each chain prints, at most every ``interval`` seconds, where it is and how long it
will still take at its pace so far::

    sample_posterior: chain 1/2, warm-up 60/100, step size 0.0312, 14 s so far, about 33 s left
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

from torch_mapirl._optional import require

__all__ = ["ProgressLines", "ProgressBar", "PROGRESS_INTERVAL_SECONDS"]

#: Seconds between two progress lines of one chain.
PROGRESS_INTERVAL_SECONDS = 10.0


class ProgressLines:
    """A Pyro ``hook_fn`` that prints a chain's progress to stderr every ``interval`` seconds.

    Args:
        chain: The chain's index (0-based).
        num_chains: How many chains the run has.
        warmup_steps: Warm-up iterations of the chain.
        num_samples: Draws after warm-up.
        then: Another hook to call on every iteration (or ``None``).
        interval: Seconds between lines.
        stream: Where lines go (stderr by default).
    """

    def __init__(
        self,
        chain: int,
        num_chains: int,
        warmup_steps: int,
        num_samples: int,
        then: Callable | None = None,
        interval: float = PROGRESS_INTERVAL_SECONDS,
        stream: TextIO | None = None,
    ) -> None:
        self.chain, self.num_chains = chain, num_chains
        self.warmup_steps, self.num_samples = warmup_steps, num_samples
        self.then, self.interval, self.stream = then, interval, stream
        self.started = self.last = time.perf_counter()

    def __call__(self, kernel, params, stage, iteration) -> None:
        """Pyro's hook signature: print a line when ``interval`` has passed since the last."""
        if self.then is not None:
            self.then(kernel, params, stage, iteration)
        now = time.perf_counter()
        if now - self.last < self.interval:
            return
        self.last = now
        print(
            self.line(stage, iteration, float(kernel.step_size), now - self.started),
            file=self.stream or sys.stderr,
            flush=True,
        )

    def line(self, stage: str, iteration: int, step_size: float, elapsed: float) -> str:
        """The progress line for ``iteration`` of ``stage`` (Pyro counts each stage from 0)."""
        phase = "warm-up" if stage.lower().startswith("warm") else "sampling"
        count = iteration + 1
        of = self.warmup_steps if phase == "warm-up" else self.num_samples
        done = count if phase == "warm-up" else self.warmup_steps + count  # iterations of the chain so far
        left = elapsed / done * (self.warmup_steps + self.num_samples - done)
        step = "" if math.isnan(step_size) else f"step size {step_size:.3g}, "  # NaN: a kernel without one
        return (
            f"sample_posterior: chain {self.chain + 1}/{self.num_chains}, {phase} {count}/{of}, "
            f"{step}{elapsed:.0f} s so far, about {left:.0f} s left in this chain"
        )


class ProgressBar:
    """A chain's progress bar on a terminal (tqdm's, which the ``mcmc`` extra installs with Pyro).

    Args:
        chain: The chain's index (0-based).
        num_chains: How many chains the run has.
        iterations: The chain's iterations, warm-up included.
        then: Another hook to call on every iteration (or ``None``).
    """

    def __init__(self, chain: int, num_chains: int, iterations: int, then: Callable | None = None) -> None:
        tqdm = require("tqdm", "mcmc", "sample_posterior's progress bar (progress=True)").tqdm
        self.name = f"chain {chain + 1}/{num_chains}"
        self.bar = tqdm(total=iterations, desc=f"{self.name} warm-up", leave=True)
        self.then = then

    def __call__(self, kernel, params, stage, iteration) -> None:
        """Pyro's hook signature: advance the bar; name the stage and the step size."""
        if self.then is not None:
            self.then(kernel, params, stage, iteration)
        if iteration == 0:
            self.bar.set_description(f"{self.name} {'warm-up' if stage == 'Warmup' else 'sampling'}")
        step_size = float(kernel.step_size)
        if not math.isnan(step_size):
            self.bar.set_postfix(step_size=f"{step_size:.3g}", refresh=False)
        self.bar.update()

    def close(self) -> None:
        """Close the bar (the runner does, also when a chain fails)."""
        self.bar.close()
