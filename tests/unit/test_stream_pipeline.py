"""The pipelined stream: the sequential predictor's forces in its order (causal and centred heads, any
stage split), each stage's torch threads, bounded frames in flight, clean shutdown, and a stage's
exception re-raised in the caller with its message."""

# the fixtures imported from test_stream are parameters of the tests here (pytest's way), not redefinitions
# ruff: noqa: F811

from __future__ import annotations

import threading
import time

import pytest
import torch

from forcevision.inference.backends import TorchBackend
from forcevision.inference.stream import StreamingPredictor, recording_frame
from forcevision.inference.stream_pipeline import PipelinedStream, StagedPrediction
from forcevision.synth.generate import generate_recordings

# the small modules, one-thread fixture and recording of the sequential predictor's tests
from tests.unit.test_stream import HEADS, _module, one_thread, recording  # noqa: F401


@pytest.fixture(scope="module")
def backends():
    return {head: TorchBackend(_module(cfg)) for head, cfg in HEADS.items()}


class Recorder:
    """A backend wrapper that records, per encoder call, the slot, the thread and its torch threads."""

    def __init__(self, inner, fail_head_at: int | None = None, delay_s: float = 0.0):
        self.inner, self.fail_head_at, self.delay_s = inner, fail_head_at, delay_s
        self.slots, self.lookbehind, self.lookahead = inner.slots, inner.lookbehind, inner.lookahead
        self.points = inner.points
        self.calls: list[tuple[str, str, int]] = []
        self.heads = 0

    def encode(self, slot, x):
        self.calls.append((slot, threading.current_thread().name, torch.get_num_threads()))
        time.sleep(self.delay_s)
        return self.inner.encode(slot, x)

    def head(self, features):
        self.heads += 1
        if self.heads == self.fail_head_at:
            raise RuntimeError(f"head broke on call {self.heads}")
        return self.inner.head(features)


@pytest.mark.parametrize(
    ("early_slots", "early_thread"),
    [((), False), (("points",), False), (("points",), True), (("points", "depth", "state"), False)],
)
@pytest.mark.parametrize(("head", "lookahead"), [("centred", 7), ("causal", 0)])
def test_pipelined_outputs_equal_the_sequential_predictor(
    head: str, lookahead: int, early_slots: tuple, early_thread: bool, recording, backends
) -> None:
    backend = backends[head]
    sequential = StreamingPredictor(backend, intrinsics=recording.intrinsics, meta=recording.meta)
    expected = [p for i in range(len(recording)) if (p := sequential.push(recording_frame(recording, i)))]
    recorder = Recorder(backend)
    with PipelinedStream(
        recorder,
        decode=lambda i: recording_frame(recording, i),  # decoding happens in the prepare stage
        early_slots=early_slots,
        early_thread=early_thread,
        intrinsics=recording.intrinsics,
        meta=recording.meta,
    ) as stream:
        assert stream.waits_for == lookahead
        stages = ["prepare", "early", "model"] if early_thread else ["prepare", "model"]
        assert [name for name, _ in stream.stages] == stages and stream.in_flight == len(stages)
        if early_thread:
            assert (
                "stage 'early' (points; torch threads 1) → stage 'model' (depth, state, head"
                in stream.describe()
            )
        outputs = list(stream.run(range(len(recording))))
    assert all(isinstance(p, StagedPrediction) for p in outputs)
    assert (
        [p.frame for p in outputs]
        == [p.frame for p in expected]
        == list(range(14 - lookahead, 40 - lookahead))
    )
    assert [p.force for p in outputs] == [p.force for p in expected]  # exactly, in the same order
    # one encode per frame and slot, each in its stage's thread
    for slot in backend.slots:
        threads = [name for s, name, _ in recorder.calls if s == slot]
        stage = ("early" if early_thread else "prepare") if slot in early_slots else "model"
        assert threads == [f"forcevision-stream-{stage}"] * 40, slot
    for p in outputs:  # arrival → force covers both stages' compute of the completing frame
        assert p.done_s > p.arrived_s and p.latency_ms >= p.timing.total_ms - 1e-6
        assert len(p.stage_ms) == len(stages) and p.timing.total_ms == pytest.approx(sum(p.stage_ms))
        assert p.timing.frame == p.frame + lookahead
    assert [p.done_s for p in outputs] == sorted(p.done_s for p in outputs)


def test_each_stage_runs_with_its_torch_threads_and_in_flight_is_bounded(recording, backends) -> None:
    recorder = Recorder(backends["causal"], delay_s=0.002)  # slow stages: pushes would pile up unbounded
    with PipelinedStream(
        recorder,
        decode=lambda i: recording_frame(recording, i),
        early_slots=["points"],
        prepare_threads=2,
        model_threads=1,
        in_flight=2,
        intrinsics=recording.intrinsics,
    ) as stream:
        done, inside = [], []
        for i in range(20):
            done += stream.push(i)
            inside.append(stream.inside)
        done += stream.flush()
        assert torch.get_num_threads() == 1  # the caller's count is untouched
        assert stream.inside == 0
    assert max(inside) == 2  # never more than in_flight frames inside
    assert [p.frame for p in done] == list(range(14, 20))
    assert {(s, n) for s, _, n in recorder.calls} == {("points", 2), ("depth", 1), ("state", 1)}
    assert "stage 'prepare' (decode, inputs, points; torch threads 2)" in stream.describe()


def test_close_stops_the_threads_and_drops_frames_inside(recording, backends) -> None:
    recorder = Recorder(backends["causal"], delay_s=0.02)
    stream = PipelinedStream(
        recorder, decode=lambda i: recording_frame(recording, i), intrinsics=recording.intrinsics, in_flight=3
    )
    for i in range(3):
        stream.push(i)
    start = time.perf_counter()
    stream.close()
    assert time.perf_counter() - start < 2.0  # at most the frame being encoded finishes
    assert not any(w.is_alive() for w in stream._workers)
    assert len({c for c in recorder.calls if c[0] == "depth"}) <= 3
    stream.close()  # twice: nothing happens
    with pytest.raises(RuntimeError, match="PipelinedStream.push: the stream is closed"):
        stream.push(0)
    with PipelinedStream(backends["causal"], intrinsics=recording.intrinsics) as stream:
        pass
    assert not any(w.is_alive() for w in stream._workers)


def test_a_stage_exception_is_raised_in_the_caller_with_its_message(recording, backends) -> None:
    def decode(i: int) -> dict:
        if i == 3:
            raise ValueError("frame 3: truncated PNG")
        return recording_frame(recording, i)

    stream = PipelinedStream(backends["causal"], decode=decode, intrinsics=recording.intrinsics)
    with pytest.raises(ValueError, match="frame 3: truncated PNG") as info:
        list(stream.run(range(10)))
    assert "(in PipelinedStream's 'prepare' stage, at pushed frame 3)" in info.value.__notes__
    with pytest.raises(ValueError, match="truncated PNG"):  # the stream stays failed
        stream.push(4)
    stream.close()  # already reported: close does not raise it again
    assert not any(w.is_alive() for w in stream._workers)

    # a frame the converter rejects: the sequential predictor's message, from the prepare stage
    frame = recording_frame(recording, 0)
    stream = PipelinedStream(backends["causal"], intrinsics=recording.intrinsics)
    stream.push({k: v for k, v in frame.items() if k != "depth"})
    with pytest.raises(ValueError, match=r"frame: no 'depth' entry"):
        stream.flush()
    stream.close()

    # the model stage: the head fails on its 2nd call; close (leaving the block) raises what nobody saw
    failing = Recorder(backends["causal"], fail_head_at=2)
    stream = PipelinedStream(
        failing, decode=lambda i: recording_frame(recording, i), intrinsics=recording.intrinsics
    )
    with pytest.raises(RuntimeError, match="head broke on call 2") as info, stream:
        for i in range(16):
            stream.push(i)
        deadline = time.perf_counter() + 30
        while stream.inside and time.perf_counter() < deadline:  # every frame through, unobserved
            time.sleep(0.01)
    assert any("'model' stage, at pushed frame 15" in note for note in info.value.__notes__)


def test_bad_arguments_are_named(recording, backends) -> None:
    backend = backends["causal"]
    with pytest.raises(ValueError, match=r"early_slots: unknown encoder slot\(s\) \['rgb'\]"):
        PipelinedStream(backend, early_slots=["rgb"], intrinsics=recording.intrinsics)
    with pytest.raises(ValueError, match="in_flight: expected a positive number of frames, got 0"):
        PipelinedStream(backend, in_flight=0, intrinsics=recording.intrinsics)
    with pytest.raises(ValueError, match="model_threads: expected a positive number of torch threads"):
        PipelinedStream(backend, model_threads=0, intrinsics=recording.intrinsics)
    with pytest.raises(ValueError, match="lookahead: the checkpoint's head needs 0 future frame"):
        PipelinedStream(backend, lookahead=7, intrinsics=recording.intrinsics)
    with pytest.raises(ValueError, match="intrinsics: the checkpoint's encoders read"):
        PipelinedStream(backend)


def test_cli_pipeline_true_writes_the_sequential_forces(tmp_path, capsys) -> None:
    import csv

    import lightning as L

    from forcevision.cli.stream import main
    from forcevision.data.loading import load_recordings
    from forcevision.data.store import write_store

    rec = generate_recordings(n_recordings=1, frames=20, rgb_size=32, depth_size=24)[0]
    write_store(rec, tmp_path / "stores" / rec.name)
    module = _module(HEADS["causal"])
    trainer = L.Trainer(
        logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu"
    )
    trainer.strategy.connect(module)
    ckpt = tmp_path / "model.ckpt"
    trainer.save_checkpoint(ckpt)
    args = [f"ckpt_path={ckpt}", f"source={tmp_path / 'stores'}", f"hydra.run.dir={tmp_path / 'run'}"]
    piped = ["pipeline=true", "pipeline_early_slots=[points]", "pipeline_threads=[1,1]"]
    assert main([*args, *piped]) == 0
    out = capsys.readouterr().out
    assert "pipelined: stage 'prepare' (decode, inputs, points; torch threads 1)" in out
    assert "pipelined, arrival → force: p50" in out
    with open(tmp_path / "run" / "stream.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    stored = load_recordings({"root": str(tmp_path / "stores" / rec.name)})[0]
    predictor = StreamingPredictor(TorchBackend(module), intrinsics=stored.intrinsics, meta=stored.meta)
    expected = [p for i in range(len(stored)) if (p := predictor.push(recording_frame(stored, i)))]
    assert [int(r["frame"]) for r in rows] == [p.frame for p in expected] == list(range(14, 20))
    assert [float(r["force"]) for r in rows] == [float(f"{p.force:.6g}") for p in expected]
    assert main([*args, "pipeline=true", "pipeline_threads=2"]) == 1
    assert "pipeline_threads: expected [prepare, model] torch threads" in capsys.readouterr().err
