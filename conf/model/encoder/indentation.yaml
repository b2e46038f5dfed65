# Each tool tip's indentation below the rest surface (rest depth + kinematics + hand-eye calibration).
name: indentation
tools: 1
