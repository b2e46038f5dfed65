# usage: python -m forcevision ply source=PATH out=DIR [frames=[0,10]] [cloud=encoder|full] [recording=NAME]
# Export depth frames as point clouds in PLY files (see docs/data-format.md), one <recording>_<frame>.ply per
# frame, binary little-endian, for MeshLab, CloudCompare or Open3D. cloud=encoder writes exactly the points
# the PointNet encoder sees (sampled and normalised as points.* says); cloud=full every valid depth pixel in
# metres with the RGB frame's colours.
source: ???          # a store, a gao2018 folder, or a folder of them (every recording in it is exported)
out: ???             # the folder for the .ply files (created; files of the same names replaced)
frames: null         # a frame index or a list of them, e.g. [0,10]; null → every frame
recording: null      # the one recording of SOURCE to export; null → all of them
cloud: encoder       # encoder (the encoder's input, normalised units) | full (metres, with colours)
points:              # cloud=encoder: how depth becomes the encoder's points (as data.points of training)
  n: 2048            # points per cloud
  sampling: stride   # stride | random | farthest
  centring: reference  # reference (fixed constants) | per_frame
show: true           # progress bar on stdout
quiet: false         # true (or FORCEVISION_QUIET=1): no progress bar

hydra:
  run:               # the files go to out; this folder only holds the ply.log of the run
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/ply/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null
  job:
    name: ply
    chdir: false
  help:
    template: ${forcevision.help:ply}
