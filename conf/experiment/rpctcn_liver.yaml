# @package _global_
# The paper's RPC-TCN (VGG16 ⊕ PointNet → concat → TCN) on the built-in synthetic liver benchmark.
# Another specimen: data=synthetic_phantom (runs land in outputs/rpctcn_phantom/…); a real recording:
# data=gao2018 data.root=<dir>.
defaults:
  - override /data: synthetic_liver
  - override /model: rpctcn

task_name: rpctcn_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
