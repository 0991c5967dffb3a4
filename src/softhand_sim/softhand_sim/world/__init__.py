"""The world the hand acts in: the object library and the scenes (fixtures and object placement),
spawned through the engine."""
