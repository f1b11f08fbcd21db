"""pamplate control: LQR design, state estimation, references and their nodes."""
