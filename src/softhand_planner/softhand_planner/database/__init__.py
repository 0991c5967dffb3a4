"""The offline grasp database: SQLite store, builder (grasp trials in parallel), CLI and contact sheets."""
