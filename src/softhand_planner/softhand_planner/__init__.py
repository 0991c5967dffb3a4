"""MVBB grasp planning, grasp database and scene filtering for underactuated hands."""
