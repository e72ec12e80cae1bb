"""The controller: the unified feedback-linearizing law, models, supervisor and the CAN node."""
