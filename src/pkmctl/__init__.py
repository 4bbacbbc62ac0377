"""pkmctl: control of parallel kinematic manipulators at very high accelerations."""
