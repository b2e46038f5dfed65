# The synthetic benchmark's generator options (forcevision.synth.generate_recordings arguments): the one
# place their defaults live. data/synthetic.yaml places them under data.synthetic (data generated in memory
# for training); synth.yaml at its top level (python -m forcevision synth writes stores).
preset: liver        # liver (soft, viscoelastic, wet) | phantom (stiffer, nearly elastic, matte)
n_recordings: 6      # recording i: viewpoint views[i % len(views)], instruments alternate
frames: 400          # per recording, 30 fps
seed: 0              # fixes everything: the same seed gives byte-identical data
rgb_size: 224        # RGB frames are rgb_size x rgb_size
depth_size: 151      # depth maps are depth_size x depth_size (uint16 mm, 0 = invalid)
views: null          # viewpoints to cycle (subset of [0, 1, 2, 3]); null → all four
n_tools: 1           # instruments pressing at once: 1 or 2
force_scale: 1.0     # multiplies the force range (the tissue modulus)
noise: true          # false → ideal sensors: no force/depth noise, no depth holes
rest_fraction: 0.1   # frames at rest before the first press (the real sample rests 27%: ~190 of 700)
elastic: false       # true → relaxation off: same scenes and presses, no hysteresis (a control)
held_out: 0          # this many more recordings after the n_recordings (recording i is the same whatever follows),
                     # held out whole as test by a training run on the generated data (data.split.held_out,
                     # if given, decides instead; a user's data.root ignores this)
