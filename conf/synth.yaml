# usage: python -m forcevision synth out=DIR [preset=liver|phantom] [layout=store|folder|video_csv|rosbag] [key=value …]
# Generate the synthetic benchmark (see docs/synthetic.md): one store per recording, out/synth-<preset>-<seed>-<i>.
# The same options under data.synthetic generate the data in memory for training.
defaults:
  - synthetic@_here_: benchmark   # the generator's options and defaults: conf/synthetic/benchmark.yaml
  - _self_

out: ???             # folder to write the stores into (one sub-folder per recording)
layout: store        # store (ready to train) | folder | video_csv | rosbag: each recording as a lab records it
                     #   (kinematics log at ~4× the frame rate on a clock 37 ms ahead, force at ~8×, the hand-eye
                     #   calibration in a file; forcevision/synth/layouts.py), with the ingest command printed
                     #   | stereo: a stereo endoscope's left/right frames and stereo.yaml, no depth
                     #   (forcevision/synth/stereo.py; ingest format=stereo computes it)
ros_version: 2       # layout=rosbag: 1 (a .bag file) | 2 (a bag folder)
baseline: 0.04       # layout=stereo: metres between the eyes (0.04 at the benchmark's 0.78 m ≈ an endoscope's
                     #   5 mm at 10 cm in disparity; 0.005 is the literal da Vinci baseline)
quiet: false         # true (or FORCEVISION_QUIET=1): no progress bar; the stores and the rate still printed

hydra:
  run:               # the stores go to out; this folder only holds the synth.log of the run
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/synth/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder: each store's meta.json records its scene (preset, view, tool, …)
  job:
    name: synth
    chdir: false
  help:
    template: ${forcevision.help:synth}
