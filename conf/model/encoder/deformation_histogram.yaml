# Share of valid pixels per bin of depth − rest depth (mm): where-free deformation, no parameters (13-d).
name: deformation_histogram
centres_mm: [-20.0, -10.0, -5.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 10.0]
