# Robot state: the first tool tip's position (x, y, z; plate frame for the synthetic benchmark), passed through.
name: state
fields: [0, 1, 2]
names: null          # what those columns must hold (meta.state_fields), e.g. [x0, y0, z0]; null: not checked
hidden: []
