# Any timm model (arch), globally pooled; preprocessing from timm's pretrained data config.
name: timm
arch: tf_efficientnet_lite0
pretrained: auto
pool: avg
feature_stage: null
input_size: null
