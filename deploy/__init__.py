"""Running the stack: the CLI, the offline simulator, the launcher, operator channel, outputs."""
