"""The simulated robot and its falls: the model, the arm-pose grid, the scenarios and the environment."""
