"""What both ends of the bus share: wire protocol, Mecanum kinematics, config schema, errors."""
