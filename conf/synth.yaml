# usage: python -m forcevision.synth out=DIR [preset=liver|phantom] [n_recordings=6] [frames=400] [seed=0] [key=value …]
# Generate the synthetic benchmark (see docs/synthetic.md): one store per recording, out/synth-<preset>-<seed>-<i>.
# The same options under data.synthetic generate the data in memory for training.
out: ???             # folder to write the stores into (one sub-folder per recording)
preset: liver        # liver (soft, viscoelastic, wet) | phantom (stiffer, nearly elastic, matte)
n_recordings: 6      # recording i: viewpoint views[i % len(views)], instruments alternate (the built-in benchmark's 6)
frames: 400          # per recording, 30 fps (at least 8)
seed: 0              # fixes everything: the same seed gives byte-identical stores
rgb_size: 224        # RGB frames are rgb_size x rgb_size
depth_size: 151      # depth maps are depth_size x depth_size (uint16 mm, 0 = invalid)
views: null          # viewpoints to cycle (subset of [0, 1, 2, 3]); null → all four
n_tools: 1           # instruments pressing at once: 1 or 2
force_scale: 1.0     # multiplies the force range (the tissue modulus)
noise: true          # false → ideal sensors: no force/depth noise, no depth holes
rest_fraction: 0.1   # share of the frames at rest before the first press, in [0, 1)
elastic: false       # true → relaxation off: same scenes and presses, no hysteresis (a control)

hydra:
  run:               # the stores go to out; this folder only holds the synth.log of the run
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/synth/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder: each store's meta.json records its scene (preset, view, tool, …)
  job:
    name: synth
    chdir: false
  help:
    template: ${forcevision.help:synth}
