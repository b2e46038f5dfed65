# Robot state: the first tool tip's position (x, y, z; plate frame for the synthetic benchmark), passed through.
name: state
fields: [0, 1, 2]
hidden: []
