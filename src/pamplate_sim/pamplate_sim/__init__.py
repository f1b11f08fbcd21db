"""pamplate simulator: nonlinear plant model, sensor models and the simulator node."""
