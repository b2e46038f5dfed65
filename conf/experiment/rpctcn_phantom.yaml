# @package _global_
# The paper's RPC-TCN (VGG16 ⊕ PointNet → concat → TCN) on the built-in synthetic phantom benchmark:
# rpctcn_liver with data=synthetic_phantom.
defaults:
  - override /data: synthetic_phantom
  - override /model: rpctcn

task_name: rpctcn_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
