"""Steps: how the engine's long computations hand control back between pieces of work.

A bake is a generator of :class:`Step` s (see :func:`radiosity_baker.core.pipeline.bake_steps`):
each ``next()`` does a bounded piece of work — a batch of shooting patches, a Gauss-Seidel
sweep, a chunk of lightmap texels — and yields where it stands; the generator's return value is
the result. A caller that wants the answer drives it with :func:`drive` (progress and cancel
callables, as every long core function takes); a caller that must stay responsive (Blender's
modal operator, driven from a timer) calls ``next()`` itself and may stop at any yield by closing
the generator — nothing outside it has changed then.
"""
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from typing import Callable, Generator, Optional

from .errors import BakeCancelled


@dataclass(frozen=True)
class Step:
    """Where a computation stands after one piece of work.

    Attributes
    ----------
    fraction : float — done, 0..1 (never decreasing within one computation)
    message : str — for a status bar ("shot 480 patches, unshot 3.2 % · about 4 s left")
    unshot_fraction : float or None — during a solve: the unsigned unshot power over the power
        that stays in the scene (what the solve stops on)
    preview : callable() → object, or None — the current partial result, computed on call and
        only valid until the next ``next()``; a solver yields (R, 3) receiver radiance, the
        pipeline a :class:`radiosity_baker.core.pipeline.Preview`
    """

    fraction: float
    message: str
    unshot_fraction: Optional[float] = None
    preview: Optional[Callable[[], object]] = None


#: A computation in steps: yields Steps, returns its result.
Steps = Generator[Step, None, object]


def drive(steps: Steps, progress: Optional[Callable[[float, str], None]] = None,
          should_cancel: Optional[Callable[[], bool]] = None):
    """Run ``steps`` to its end and return its result.

    ``progress(fraction, message)`` is called after every step; ``should_cancel()`` before
    every step: when it returns True the computation is closed (its ``finally`` clauses run) and
    :class:`BakeCancelled` raised.
    """
    while True:
        if should_cancel is not None and should_cancel():
            steps.close()
            raise BakeCancelled("Bake cancelled; nothing was written")
        try:
            step = next(steps)
        except StopIteration as stop:
            return stop.value       # finished: a cancel now would throw the result away
        if progress is not None:
            progress(step.fraction, step.message)


def mapped(steps: Steps, fn: Callable[[Step], Step]):
    """``steps`` with every Step passed through ``fn``; returns the inner result (and closes
    the inner computation when closed itself)."""
    try:
        while True:
            try:
                step = next(steps)
            except StopIteration as stop:
                return stop.value
            yield fn(step)
    finally:
        steps.close()


def scaled(steps: Steps, lo: float, hi: float):
    """``steps`` with fractions mapped onto [lo, hi]; returns the inner result."""
    return mapped(steps, lambda s: replace(s, fraction=lo + (hi - lo) * s.fraction))


#: Seconds between the steps :func:`in_background` yields while its work runs.
POLL_SECONDS = 0.05


def in_background(fn, *args, fraction=0.0, message=""):
    """Steps that run ``fn(*args)`` on a worker thread and return its result, yielding
    ``Step(fraction, message)`` every :data:`POLL_SECONDS` while it runs.

    For a piece of work that cannot be split without changing the answer (a batch of
    form-factor rows, whose random numbers depend on the batch): it runs exactly as it would in
    line — numpy and Embree release the GIL — while the caller gets control back to stay
    responsive. Closing the generator waits for the work to end (it uses the caller's Embree
    scene), then stops.
    """
    with ThreadPoolExecutor(1, thread_name_prefix="radiosity") as pool:
        future = pool.submit(fn, *args)
        while not wait([future], timeout=POLL_SECONDS).done:
            yield Step(fraction, message)
        return future.result()
