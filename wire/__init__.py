"""The messages the drone, the ground station, the motion capture and the SITL simulator
exchange (SPEC §9): one module, `wire.messages`, that every sender and receiver uses."""
