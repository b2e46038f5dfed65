# usage: python -m forcevision bench [quick=true] [threads=N] [device=cuda] [out=FILE.json] [docs=docs/performance.md]
# One inference benchmark: encode once per frame vs once per window, the sequence-level TCN,
# all-in streaming fps (lite0 + PointNet + causal TCN; the paper's VGG16 RPC-TCN; fp32, bf16 where native and
# the image slot int8), VGG16 against this CPU's fp32 / bf16 matmul and int8 GEMM rates, the int8 image
# encoders' cost in features, the goal numbers for a 2-core AVX2 CPU (goals_avx2), ONNX agreement and
# latency. Side by side in one run: read the ratios, not the absolute times.
source: ../shared/data/gao2018-liver-1-1   # gao2018 recording whose PNGs the streams decode; missing → synthetic (said)
frames: 140          # frames streamed per composition (the first 20 warm up and are not counted)
extract_frames: 80   # frames of the once-per-frame vs once-per-window comparison
quick: false         # true → tiny sizes (a smoke run of every measurement, numbers meaningless)
pipelined: true      # also time the pipelined streams (forcevision.benchmarks.stream.PIPELINE_CONFIGS)
threads: null        # torch CPU threads; null → torch's default
budget_s: 20         # seconds one measurement may take: past it, fewer repeats or frames of the same work (at least
                     # one repeat, 20 timed frames), so the bench fits a slow CPU (an AVX2-only one emulates bf16);
                     # null → every repeat and frame
int8_calibration: 32 # frames that calibrate each int8 image slot: every other one of the bench's first 2 × N frames
                     # (deterministic; quick → 8); the int8 streams and the int8 section share the graph
int8_cache_dir: .cache/forcevision/bench-int8  # the int8 graphs (keyed by weights + calibration frames), built
                     # once (~25 s each, timed apart, never in a rate); null → a temporary folder for the run
int8_mae: null       # a bench/int8.py --mae output (JSON): its force-MAE cost of int8 goes into int8.mae and
                     # goals_avx2; null → not stated (the bench never trains)
device: cpu          # cpu | cuda: cuda also measures the matmul rates, VGG16 and the streams on the GPU (an error
                     # on a machine without one)
out: null            # the results (JSON, with the machine's record and the bench's wall time); null → bench.json in
                     # the run dir (hydra.run.dir), never in docs/
docs: null           # a markdown file that gets the tables in this CPU kind's section (<!-- bench:start CPU (ISA) -->
                     # … <!-- bench:end CPU (ISA) -->, added when missing; other CPU kinds' sections are kept)

hydra:
  run:
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/bench/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null
  job:
    name: bench
    chdir: false
  help:
    template: ${forcevision.help:bench}
