# PointNet whose points carry a 4th channel: displacement along the view ray from the rest depth (cm).
name: pointnet
transforms: true
displacement: true
