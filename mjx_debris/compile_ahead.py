"""Compiling programs in the background, and a main thread that waits on them and on signals: task 2 compiles while
task 1 trains, the final evaluation's rollout while task 2 trains, and Ctrl-C or SIGTERM stops a run within a
second, even while it compiles."""

from __future__ import annotations

import concurrent.futures
import signal
import sys
import threading
import time
from typing import Any, Callable

import jax

from mjx_debris import training
from mjx_debris.progress import clock


class Interrupt:
    """SIGINT/SIGTERM set a flag: the loop checkpoints after the current epoch and exits, or, while it waits for a
    program to compile (nothing owed yet), stops at once. A second signal raises KeyboardInterrupt."""

    def __init__(self):
        self.requested, self.name, self.waiting = False, "", False
        self._old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum, _frame):
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested, self.name = True, signal.Signals(signum).name
        if not self.waiting:
            print(f"\n{self.name}: finishing this epoch and writing a checkpoint...", flush=True)

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)


_compile_threads: list[threading.Thread] = []


def compiling() -> bool:
    """Whether a CompileAhead is still compiling. The interpreter's teardown aborts the process ("FATAL:
    exception not rethrown") if it stops a thread inside XLA's compiler, so train.py then exits with os._exit."""
    return any(t.is_alive() for t in _compile_threads)


class Background:
    """Programs traced and compiled by `work()` in a daemon thread; the main thread waits on them, reporting the
    wait, and stops within a second on a signal (an interrupted run exits without waiting for the thread)."""

    def __init__(self, work: Callable[[], Any], phase: str):
        self.phase, self._result = phase, None
        self._thread = threading.Thread(target=self._run, args=(work,), daemon=True)
        self._thread.start()
        _compile_threads.append(self._thread)

    def _run(self, work) -> None:
        try:
            self._result = work()
        except BaseException as e:  # re-raised in the main thread by get()
            self._result = e

    def describe(self) -> str:
        return self.phase

    def ready(self) -> bool:
        return not self._thread.is_alive()

    def wait(self, interrupt: Interrupt, started: float) -> bool:
        """Block until compiled, printing which programs and the seconds so far (one line rewritten on a terminal,
        a line every 15 s otherwise); False as soon as `interrupt` is requested."""
        t0, shown, tty = time.perf_counter(), 0.0, sys.stdout.isatty()
        interrupt.waiting = True
        try:
            while not self.ready() and not interrupt.requested:
                self._thread.join(0.25)
                waited = time.perf_counter() - t0
                line = f"compiling {self.describe()}: {waited:.0f} s, {clock(time.perf_counter() - started)} elapsed"
                if tty:
                    print(f"\r{line}   ", end="", flush=True)
                elif waited - shown >= 15:
                    print(line, flush=True)
                    shown = waited
            if tty:
                print(flush=True)
        finally:
            interrupt.waiting = False
        return not interrupt.requested

    def get(self):
        """What `work` returned (blocks until it is compiled; re-raises a failed compile)."""
        self._thread.join()
        if isinstance(self._result, BaseException):
            raise self._result
        return self._result


class CompileAhead(Background):
    """A task's epoch function and, for a task that starts afresh (`with_init`), its init, traced and compiled for
    their inputs' shapes in the background: task 2 compiles while task 1 trains. XLA compiles the epoch and the
    init at once, off the GIL. Tracing holds the GIL, so a CompileAhead given `after` starts tracing once that one
    has been traced, during its compile. Each traces from cleared JAX caches: a program lowered after another one
    shares its cached pieces and comes out different, so that task 2's would miss the persistent compilation cache
    when a resume starts in task 2."""

    def __init__(self, task: training.Task, with_init: bool, after: CompileAhead | None = None):
        self.task, self.with_init, self._init = task, with_init, None
        self.carry_like = None  # the shapes and shardings of the task's carry, once traced
        self.traced = threading.Event()
        super().__init__(lambda: self._compile(after), "waiting for task 1 to trace" if after else "tracing")

    def _compile(self, after: CompileAhead | None):
        try:
            if after is not None:
                after.traced.wait()
            self.phase = "tracing"
            jax.clear_caches()
            self.carry_like = training.abstract_seeds(self.task)
            lowered = self.task.epoch_fn.lower(self.carry_like)
            init = self.task.init_fn.lower(*training.abstract_init_inputs(self.task)) if self.with_init else None
            self.traced.set()
            self.phase = "compiling with XLA"
            if init is None:
                return lowered.compile()
            with concurrent.futures.ThreadPoolExecutor(1) as pool:
                init_compiled = pool.submit(init.compile)
                epoch = lowered.compile()
                self._init = init_compiled.result()
                return epoch
        finally:
            self.traced.set()

    def describe(self) -> str:
        programs = "epoch and init" if self.with_init else "epoch"
        return f"task {self.task.task}'s {programs} ({self.phase})"

    def init_seeds(self, key: jax.Array, agents) -> training.Carry:
        """`training.init_seeds` of the task through its init compiled here (blocks until both are compiled)."""
        self.get()
        return training.init_seeds(self.task, key, agents, self._init)


class CompileEvaluation(Background):
    """The final evaluation's rollout, lowered by `lower(after.carry_like)` (`evaluate.lowered_rollout` for the
    carry's agents) and compiled in the background once `after`, the last task's programs, are compiled: while that
    task trains."""

    def __init__(self, lower: Callable[[training.Carry], jax.stages.Lowered], after: CompileAhead):
        super().__init__(lambda: self._compile(lower, after),
                         "the final evaluation's rollout (waiting for the last task's programs)")

    def _compile(self, lower, after: CompileAhead):
        after._thread.join()
        self.phase = "the final evaluation's rollout (tracing)"
        lowered = lower(after.carry_like)
        self.phase = "the final evaluation's rollout (compiling with XLA)"
        return lowered.compile()
