# A recording in the layout of the paper's public example (rgbimage*/, depthimage*/, Force_ori/).
defaults:
  - synthetic        # the shared data options (split, points, loader); its synthetic: node is unused here
  - _self_
root: ???            # e.g. data.root=../shared/data/gao2018-liver-1-1
format: gao2018
