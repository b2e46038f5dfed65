# The synthetic benchmark (synthetic.yaml), phantom preset.
defaults: [synthetic, _self_]
synthetic: {preset: phantom}
