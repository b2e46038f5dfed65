# usage: python -m forcevision export ckpt_path=FILE out=DIR [format=onnx] [opset=18] [check=true] [runs=20]
# Export a checkpoint for deployment (see docs/export.md): one ONNX graph per encoder slot (frames [N, ...] as
# the data layer delivers them → raw features [N, D]), one head graph (raw features {slot: [B, W, D]} → force
# in newtons [B]) and manifest.json. check=true runs every graph in onnxruntime against torch on seeded random
# inputs (the export fails above tolerance) and times both at batch 1.
defaults:
  - _self_

ckpt_path: ???       # the Lightning checkpoint to export (a training run's checkpoints/*.ckpt)
format: onnx         # export format; valid: onnx
out: ???             # folder for the graphs and manifest.json (created; files of an earlier export replaced)
opset: 18            # ONNX opset, ≥ 17 (a timm encoder that resizes frames with antialiasing needs 18)
check: true          # compare each graph with torch in onnxruntime (max |diff| ≤ tolerance) and time both
tolerance: 1.0e-4    # largest |onnx − torch| allowed: raw features for encoders, newtons for the head
runs: 20             # timed runs per graph at batch 1 (the median is reported)
threads: null        # intra-op threads of torch and onnxruntime in the check; null → torch.get_num_threads()
seed: 0              # seed of the random check inputs
shapes:              # one frame's shape per modality, without N: the frames the encoders will be fed
  rgb: [3, 224, 224]         # uint8 C×H×W (the synthetic benchmark's rgb_size; your camera's for real data)
  depth: [1, 151, 151]       # float32 metres (the synthetic benchmark's depth_size)
  deformation: [2, 151, 151]
  points: null               # null → [points.n of the checkpoint, 3] (4 with displacement)
  indentation: null          # null → [the encoder's tools]
  state: null                # null → [max(fields) + 1]; the graph accepts any wider state
plugins:
  dirs: []           # extra plugin folders, for checkpoints built with plugin components

hydra:
  run:               # the graphs go to out; this folder only holds the export.log of the run
    dir: ${oc.env:FORCEVISION_OUTPUTS,outputs}/export/${now:%Y-%m-%d}_${now:%H-%M-%S}
  output_subdir: null  # no .hydra folder: manifest.json records what was exported
  job:
    name: export
    chdir: false
  help:
    template: ${forcevision.help:export}
