# A recording in the layout of the paper's public example (rgbimage*/, depthimage*/, Force_ori/).
defaults:
  - synthetic_liver
  - _self_
root: ???            # e.g. data.root=../shared/data/gao2018-liver-1-1
format: gao2018
