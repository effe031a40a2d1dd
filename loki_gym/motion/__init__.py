"""Motion in the kitchen: the Cartesian controller and the plans that drive it."""
