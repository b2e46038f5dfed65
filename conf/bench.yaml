# usage: python -m forcevision bench [quick=true] [out=FILE.json] [docs=docs/performance.md] [key=value …]
# One inference benchmark: encode once per frame vs once per window, the sequence-level TCN,
# all-in streaming fps (lite0 + PointNet + causal TCN; the paper's VGG16 RPC-TCN), VGG16 against the bf16
# matmul rate, ONNX agreement and latency. Side by side in one run: read the ratios, not the absolute times.
source: ../shared/data/gao2018-liver-1-1   # gao2018 recording whose PNGs the streams decode; missing → synthetic (said)
frames: 140          # frames streamed per composition (the first 20 warm up and are not counted)
extract_frames: 80   # frames of the once-per-frame vs once-per-window comparison
quick: false         # true → tiny sizes (a smoke run of every measurement, numbers meaningless)
pipelined: true      # also time the pipelined streams (forcevision.benchmarks.stream.PIPELINE_CONFIGS)
threads: null        # torch CPU threads; null → torch's default
out: null            # the results (JSON, with the machine's record); null → bench.json in the run dir (hydra.run.dir)
docs: null           # a markdown file whose <!-- bench:start --> … <!-- bench:end --> section gets the tables

hydra:
  run:
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/bench/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null
  job:
    name: bench
    chdir: false
  help:
    template: ${forcevision.help:bench}
