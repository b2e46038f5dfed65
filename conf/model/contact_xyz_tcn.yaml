# Contact-TCN for the 3-axis force: the tool tip's indentation below the rest surface (as contact_tcn), the tip's
# sideways velocity (the direction of friction and drag) and its shaft's axis (the shear of an oblique press), all
# from the kinematics; fused with their products (load × direction, load × tilt) → TCN, with one head per axis
# (model.target=xyz).
defaults:
  - encoder@encoders.indentation: indentation
  - encoder@encoders.state: state
  - fusion: products
  - temporal: tcn
  - _self_

encoders:
  state:
    fields: [3, 4, 6, 7]  # vx, vy (m/s) and the shaft axis' ax, ay of the first tool (plate frame)
    names: [vx0, vy0, ax0, ay0]  # what those columns must hold (meta.state_fields): checked before training
target: xyz
