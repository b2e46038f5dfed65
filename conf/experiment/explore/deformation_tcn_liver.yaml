# @package _global_
# deformation_tcn on the built-in synthetic liver benchmark; the depth CNN trains with the head (end_to_end).
#   python -m forcevision experiment=explore/deformation_tcn_liver [data=synthetic_phantom]
defaults:
  - override /data: synthetic_liver
  - override /model: deformation_tcn

task_name: deformation_tcn_${oc.select:data.synthetic.preset,custom}   # the run folder names the specimen
train_mode: end_to_end
