"""drake-avic: adaptive variable impedance control for changing-contact
manipulation (Sidhik, Sridharan & Ruiken), built on Drake.

Entry points: `config.load_scenario`, `closed_loop.build_closed_loop` (the world of
`station.build_station` and the controller stack of `controllers.build_controller`),
`runner.run_trials`,
the `drake-avic` command (`cli.py`); README.md has a tour, docs/architecture.md the map.
"""
__version__ = "0.1.0"
