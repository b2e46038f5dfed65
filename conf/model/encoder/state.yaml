# Robot state: the first tool tip's position (x, y, z; plate frame for the synthetic benchmark), passed through.
name: state
fields: [0, 1, 2]
names: [x0, y0, z0]  # what those columns must hold (meta.state_fields); null: not checked
hidden: []
