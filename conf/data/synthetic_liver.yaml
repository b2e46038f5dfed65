# The synthetic benchmark (synthetic.yaml), liver preset.
defaults: [synthetic, _self_]
synthetic: {preset: liver}
