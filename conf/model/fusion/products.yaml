# Concatenate, plus every product of two features from different slots (for small slots: contact, kinematics).
name: products
