"""The compliant-underactuated-hand emulator (adaptive synergies, paper eqs. 2-8) on the engine, the
worlds it runs in (SimWorld) and the grasp trial."""
