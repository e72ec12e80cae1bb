"""Recording a run outside the control loop's process."""
