"""The synthetic emulated-Mars yard: terrain, rocks, hall, textures, rover path, sensors, and the generator
behind ``ctem synth``."""
