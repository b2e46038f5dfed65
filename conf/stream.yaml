# usage: python -m forcevision stream ckpt_path=FILE source=DIR [lookahead=N] [realtime=true] [max_frames=N]
# Live force estimation: replay a recording (a store or gao2018 folder, or a folder of them) frame by frame
# through a checkpoint, as a camera would deliver it. Each frame is encoded once per encoder; a frame's force
# comes out when the head's window around it is complete (at once for a causal head, lookahead frames later
# for a centred one). Prints p50/p99 latency per frame and the frame rate; writes stream.csv
# (frame, force, latency_ms) to the run folder.
ckpt_path: ???       # the checkpoint (.ckpt) of a training run
source: ???          # a recording folder (store or gao2018 layout), or a folder of recording folders
recording: null      # which recording of source to replay: its name or index; null → the first
lookahead: null      # frames an output waits for; null → the checkpoint head's (0 for a causal head);
                     # any other value is an error (the head's window is fixed by training)
realtime: false      # true → push each frame at its timestamp (sleeping in between), as a live camera would
max_frames: null     # stop after N frames; null → the whole recording
rest_frames: null    # deformation / indentation / displacement / rgb_change inputs: the rest depth (rest image) is
                     # the per-pixel median of the first N frames; null → of all frames (as forcevision.cli.eval)
device: cpu          # cpu | cuda | auto
precision: null      # the encoders' precision: auto | 32 | bf16, or per slot ({rgb: auto, points: 32}); auto → bf16
                     # where the device computes it natively, else 32; null → the checkpoint's (its extract_precision);
                     # int8: the image encoders as int8 onnxruntime graphs (forcevision.inference.int8; needs the
                     # onnx extra), calibrated on int8_calibration_frames frames spread over the replayed recording;
                     # per slot also inductor (the encoder compiled by torch's inductor, fp32) or int8-inductor
                     # (static int8 in torch, oneDNN kernels; PointNet too), e.g. {rgb: inductor, points: int8-inductor}:
                     # the fastest torch-only stream on an AVX2 CPU (docs/performance.md); compiled before the first frame
int8_calibration_frames: 32  # with int8: frames the activation ranges are calibrated on
int8_cache_dir: null # with int8: keep the quantised graphs here (keyed by weights + calibration); null → rebuilt per run
onnx: null           # an export folder of this checkpoint (python -m forcevision export): run its graphs in
                     # onnxruntime instead of torch
onnx_slots: null     # with onnx: the encoder slots (and `head`) run in onnxruntime, the rest in torch, e.g.
                     # [rgb, head]; null → every slot and the head
channels_last: false # true → channels-last memory format for the encoders (faster convolutions on GPUs)
threads: null        # torch CPU threads; null → torch's default (1 is steadier on a busy machine)
pipeline: false      # true → pipelined (forcevision.inference.stream_pipeline): each frame's preparation (and the
                     # pipeline_early_slots encoders) in one thread, the other encoders and the head in
                     # another, overlapping across frames; latency is then arrival → force
pipeline_early_slots: []  # with pipeline: encoder slots run in the preparation thread, e.g. [points]
pipeline_early_thread: false  # with pipeline: true → those slots get a thread of their own (3 stages)
pipeline_threads: null    # with pipeline: torch threads [prepare, model], e.g. [1, 1]; null → threads each
plugins:
  dirs: []           # extra plugin folders whose components the checkpoint uses

hydra:
  run:               # stream.csv and the stream.log of the run go here
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/stream/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder
  job:
    name: stream
    chdir: false
  help:
    template: ${forcevision.help:stream}
