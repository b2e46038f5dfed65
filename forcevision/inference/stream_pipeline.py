"""A pipelined live stream: frame preparation and the model overlap across frames, in worker threads.

A :class:`~forcevision.inference.stream.StreamingPredictor` spends, per frame, the sum of decode, preprocessing,
points, every encoder and the head. :class:`PipelinedStream` splits that into stages, each a worker
thread with its own torch thread count: stage ``prepare`` decodes frame t+1 (``decode``), converts it to
model inputs and runs the ``early_slots`` encoders (e.g. PointNet) while stage ``model`` runs the other
encoders (e.g. the image backbone), the ring buffer and the head of frame t (``early_thread``: the
early encoders get a stage of their own between the two). onnxruntime, torch and
OpenCV release the GIL in their kernels, so the stages run at once on two cores and the throughput is
set by the slower stage instead of the sum. The outputs are the sequential predictor's, in the same
order: stage ``model`` drives one ``StreamingPredictor`` (``push_inputs``), frame by frame.

At most ``in_flight`` frames are inside at once (``push`` blocks while they are): memory stays bounded
and a frame waits at most for the ones ahead of it. ``close()`` (or leaving a ``with`` block) stops the
threads; an exception in a stage is re-raised, with a note naming the stage and the frame, by the next
``push``, ``poll``, ``flush`` or ``close``, and the stream stops taking frames.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from forcevision.data.frames import PointCloudSpec
from forcevision.data.recording import Intrinsics
from forcevision.inference.backends import InferenceBackend
from forcevision.inference.stream import Prediction, PushTiming, StreamingPredictor

__all__ = ["PipelinedStream", "StagedPrediction"]

_STOP = object()  # the end-of-stream marker passed down the stages
_POLL_S = 0.05  # how often a blocked caller looks for a failed stage or a closed stream


@dataclass(frozen=True)
class StagedPrediction(Prediction):
    """A pipelined output: the force of ``frame`` and when it came out.

    ``latency_ms`` is from the arrival of the frame that completed the window (``push`` accepted it) to
    its force, waiting between the stages included; ``timing.total_ms`` is compute only (the sum of
    that frame's stage times). ``arrived_s`` and ``done_s`` are ``time.perf_counter()`` seconds;
    ``stage_ms`` the times of that frame in each stage, in order (``PipelinedStream.stages``).
    """

    arrived_s: float = 0.0
    done_s: float = 0.0
    stage_ms: tuple[float, ...] = ()


@dataclass
class _Item:
    """One frame on its way through the stages."""

    index: int
    arrived: float
    frame: Any = None
    inputs: dict[str, torch.Tensor] | None = None
    encoded: dict[str, torch.Tensor] | None = None
    prepare_ms: float = 0.0
    early_ms: float = 0.0
    stage_ms: list[float] = field(default_factory=list)


def _threads(value: int | None, key: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) < 1:
        raise ValueError(f"{key}: expected a positive number of torch threads or None, got {value!r}")
    return int(value)


class PipelinedStream:
    """Frames in, forces out, with preparation and the model overlapping: ``push(frame) → [outputs]``.

    ``backend``, ``lookahead``, ``points``, ``rest_depth``, ``rest_rgb``, ``intrinsics``, ``depth_scale`` and ``meta``
    are :class:`~forcevision.inference.stream.StreamingPredictor`'s. ``decode`` (default: none) turns what
    ``push`` is given (e.g. PNG paths, encoded bytes) into the frame mapping, in stage ``prepare``.
    ``early_slots`` are the encoder slots run in stage ``prepare`` (the rest run in stage ``model``);
    with ``early_thread`` they run in a stage ``early`` of their own, between the two (three threads:
    on two cores the OS shares out the time a lighter stage leaves). ``prepare_threads`` (the stages
    before ``model``) and ``model_threads`` are each stage's torch intra-op threads (None: the
    caller's count; per thread for torch's OpenMP kernels, e.g. oneDNN convolutions and bf16 matmuls,
    while MKL's fp32 matmuls keep one process-wide count, the caller's); onnxruntime sessions keep
    the threads they were made with. ``in_flight`` bounds the frames inside at once (None: one per
    stage).
    One thread (the caller) pushes.

    ``push`` returns the outputs (:class:`StagedPrediction`) that came out since the last call, oldest
    first; ``flush`` waits for every pushed frame and returns the rest; ``run(frames)`` does both.
    """

    def __init__(
        self,
        backend: InferenceBackend,
        lookahead: int | None = None,
        *,
        decode: Callable[[Any], Mapping[str, Any]] | None = None,
        early_slots: Iterable[str] = (),
        early_thread: bool = False,
        prepare_threads: int | None = None,
        model_threads: int | None = None,
        in_flight: int | None = None,
        points: PointCloudSpec | Mapping[str, Any] | None = None,
        rest_depth: np.ndarray | None = None,
        intrinsics: Intrinsics | Mapping[str, float] | None = None,
        depth_scale: float = 0.001,
        meta: Mapping[str, Any] | None = None,
        rest_rgb: np.ndarray | None = None,
    ) -> None:
        self.predictor = StreamingPredictor(
            backend,
            lookahead,
            points=points,
            rest_depth=rest_depth,
            intrinsics=intrinsics,
            depth_scale=depth_scale,
            meta=meta,
            rest_rgb=rest_rgb,
        )
        self.early_slots = tuple(
            str(s) for s in ([early_slots] if isinstance(early_slots, str) else early_slots)
        )
        unknown = sorted(set(self.early_slots) - set(self.predictor.slots))
        if unknown:
            raise ValueError(
                f"early_slots: unknown encoder slot(s) {unknown}; the checkpoint has "
                f"{sorted(self.predictor.slots)}"
            )
        split = bool(early_thread) and bool(self.early_slots)
        #: the stages in order: (name, what it does per frame)
        self.stages: list[tuple[str, Callable[[_Item], Any]]] = [
            *([("prepare", self._inputs), ("early", self._early)] if split else [("prepare", self._prepare)]),
            ("model", self._model),
        ]
        in_flight = len(self.stages) if in_flight is None else in_flight
        if isinstance(in_flight, bool) or not isinstance(in_flight, int | np.integer) or in_flight < 1:
            raise ValueError(f"in_flight: expected a positive number of frames, got {in_flight!r}")
        self.in_flight = int(in_flight)
        # torch's count is per thread (OpenMP), set on a thread's first torch call from a process-wide
        # value that the last ``set_num_threads`` wrote: the caller's is fixed first, then each
        # worker sets its own, then the caller writes its count back as the process-wide one
        caller_threads = torch.get_num_threads()
        self.prepare_threads = _threads(prepare_threads, "prepare_threads") or caller_threads
        self.model_threads = _threads(model_threads, "model_threads") or caller_threads
        self._decode = decode
        self._room = threading.Semaphore(self.in_flight)
        self._changed = threading.Condition()
        self._outputs: deque[StagedPrediction] = deque()
        self._pushed = 0
        self._completed = 0
        self._error: BaseException | None = None
        self._reported = False
        self._stopping = threading.Event()
        self._closed = False
        # one queue into each stage; unbounded, but never holding more than in_flight frames
        queues: list[queue.Queue[Any]] = [queue.Queue() for _ in self.stages]
        self._inbox = queues[0]
        self._ready = threading.Barrier(len(self.stages) + 1)
        self._workers = [
            threading.Thread(
                target=self._work,
                args=(
                    name,
                    step,
                    queues[i],
                    queues[i + 1] if i + 1 < len(queues) else None,
                    self.model_threads if name == "model" else self.prepare_threads,
                ),
                name=f"forcevision-stream-{name}",
                daemon=True,
            )
            for i, (name, step) in enumerate(self.stages)
        ]
        for worker in self._workers:
            worker.start()
        self._ready.wait()
        torch.set_num_threads(caller_threads)

    # -- the stages (worker threads) ------------------------------------------------------------------
    def _inputs(self, item: _Item) -> _Item:
        """Stage ``prepare`` with ``early_thread``: decode and model inputs."""
        start = time.perf_counter()
        frame = item.frame if self._decode is None else self._decode(item.frame)
        item.frame = None
        item.inputs = self.predictor.converter(frame)
        item.prepare_ms = (time.perf_counter() - start) * 1e3
        item.stage_ms.append(item.prepare_ms)
        return item

    def _early(self, item: _Item) -> _Item:
        """Stage ``early``: the early encoders."""
        start = time.perf_counter()
        item.encoded = self.predictor.encode(item.inputs or {}, self.early_slots)
        StreamingPredictor._sync(list(item.encoded.values()))
        item.early_ms = (time.perf_counter() - start) * 1e3
        item.stage_ms.append(item.early_ms)
        return item

    def _prepare(self, item: _Item) -> _Item:
        """Stage ``prepare``: decode, model inputs, the early encoders."""
        self._early(self._inputs(item))
        item.stage_ms[-2:] = [sum(item.stage_ms[-2:])]
        return item

    def _model(self, item: _Item) -> None:
        """Stage ``model``: the other encoders, the ring buffer and the head; the output is queued."""
        start = time.perf_counter()
        out = self.predictor.push_inputs(item.inputs or {}, item.encoded, start=start)
        done = time.perf_counter()
        staged = None
        if out is not None:
            stage_ms = (*item.stage_ms, (done - start) * 1e3)
            timing = PushTiming(
                frame=item.index,
                prepare_ms=item.prepare_ms,
                encode_ms=item.early_ms + out.timing.encode_ms,
                head_ms=out.timing.head_ms,
                total_ms=sum(stage_ms),
            )
            staged = StagedPrediction(
                frame=out.frame,
                force=out.force,
                latency_ms=(done - item.arrived) * 1e3,
                timing=timing,
                lower=out.lower,
                upper=out.upper,
                arrived_s=item.arrived,
                done_s=done,
                stage_ms=stage_ms,
            )
        with self._changed:
            if staged is not None:
                self._outputs.append(staged)
            self._completed += 1
            self._changed.notify_all()
        self._room.release()

    def _work(
        self,
        stage: str,
        step: Callable[[_Item], Any],
        source: queue.Queue[Any],
        sink: queue.Queue[Any] | None,
        threads: int,
    ) -> None:
        """A worker: ``step`` on every item of ``source`` in order, results to ``sink``, until the stop
        marker. After a failure (or ``close``) items are dropped, their room given back."""
        torch.get_num_threads()  # this thread's count is initialised now, so the next line sticks
        torch.set_num_threads(threads)
        self._ready.wait()
        while True:
            item = source.get()
            if item is _STOP:
                if sink is not None:
                    sink.put(_STOP)
                return
            if self._error is not None or self._stopping.is_set():
                self._drop()
                continue
            try:
                result = step(item)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                exc.add_note(f"(in PipelinedStream's '{stage}' stage, at pushed frame {item.index})")
                with self._changed:
                    if self._error is None:
                        self._error = exc
                    self._changed.notify_all()
                self._drop()
                continue
            if sink is not None:
                sink.put(result)

    def _drop(self) -> None:
        """Count a frame that will give no output as done (after a failure or on close)."""
        with self._changed:
            self._completed += 1
            self._changed.notify_all()
        self._room.release()

    # -- the caller's side -----------------------------------------------------------------------------
    def _raise_error(self) -> None:
        if self._error is not None:
            self._reported = True
            raise self._error

    def _take(self) -> list[StagedPrediction]:
        with self._changed:
            out = list(self._outputs)
            self._outputs.clear()
        return out

    @property
    def pushed(self) -> int:
        """Frames accepted so far."""
        return self._pushed

    @property
    def inside(self) -> int:
        """Frames pushed whose output (or its absence, while the window fills) is not out yet."""
        with self._changed:
            return self._pushed - self._completed

    @property
    def waits_for(self) -> int:
        """Future frames an output waits for (the head's lookahead)."""
        return self.predictor.waits_for

    def describe(self) -> str:
        """One line: the predictor's window and the stage split."""
        late = [s for s in self.predictor.slots if s not in self.early_slots]
        does = {
            "prepare": ["decode", "inputs", *(self.early_slots if len(self.stages) == 2 else [])],
            "early": list(self.early_slots),
            "model": [*late, "head"],
        }
        stages = " → ".join(
            f"stage '{name}' ({', '.join(does[name])}; torch threads "
            f"{self.model_threads if name == 'model' else self.prepare_threads})"
            for name, _ in self.stages
        )
        return f"{self.predictor.describe()}; pipelined: {stages}, {self.in_flight} frame(s) in flight"

    def push(self, frame: Any) -> list[StagedPrediction]:
        """Hand over the next frame (blocks while ``in_flight`` frames are inside); the outputs ready now."""
        if self._closed:
            raise RuntimeError("PipelinedStream.push: the stream is closed")
        self._raise_error()
        while not self._room.acquire(timeout=_POLL_S):
            self._raise_error()
        item = _Item(index=self._pushed, arrived=time.perf_counter(), frame=frame)
        with self._changed:
            self._pushed += 1
        self._inbox.put(item)
        return self.poll()

    def poll(self) -> list[StagedPrediction]:
        """The outputs that came out since the last call (oldest first), without waiting."""
        self._raise_error()
        return self._take()

    def flush(self, timeout: float | None = None) -> list[StagedPrediction]:
        """Wait until every pushed frame is through (at most ``timeout`` s); the outputs not yet returned."""
        deadline = None if timeout is None else time.perf_counter() + timeout
        with self._changed:
            while self._completed < self._pushed and self._error is None:
                left = _POLL_S if deadline is None else min(_POLL_S, deadline - time.perf_counter())
                if left <= 0:
                    raise TimeoutError(
                        f"PipelinedStream.flush: {self._pushed - self._completed} frame(s) still inside "
                        f"after {timeout} s"
                    )
                self._changed.wait(left)
        return self.poll()

    def run(self, frames: Iterable[Any]) -> Iterator[StagedPrediction]:
        """Push every frame as fast as the stream takes them; yield each output as it comes, in order."""
        for frame in frames:
            yield from self.push(frame)
        yield from self.flush()

    def close(self) -> None:
        """Stop the stages (frames still inside are dropped) and wait for their threads; raise a stage's
        exception nobody has seen yet. Closing twice is a no-op."""
        if not self._closed:
            self._closed = True
            self._stopping.set()
            self._inbox.put(_STOP)
            for worker in self._workers:
                worker.join()
        if self._error is not None and not self._reported:
            self._raise_error()

    def __enter__(self) -> PipelinedStream:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self._reported = True  # the exception already leaving the block wins
        self.close()
