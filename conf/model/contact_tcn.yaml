# Contact-TCN: the tool tip's indentation below the rest surface (rest depth fitted without labels on the
# training frames, robot kinematics, hand-eye calibration) → Hertz-like features → TCN over 15 frames.
defaults:
  - encoder@encoders.indentation: indentation
  - fusion: concat
  - temporal: tcn
  - _self_
