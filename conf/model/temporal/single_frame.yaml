# The target frame only (no temporal context).
name: single_frame
