"""pvtol-mav: the PVTOL nested-saturation controller of the chapter, flown over MAVLink.

Layers, lowest first (a layer imports only those below it):

1. control math, pure: :mod:`pvtol_mav.control`, :mod:`pvtol_mav.model`, :mod:`pvtol_mav.sim`;
2. MAVLink link and autopilot dialects;
3. offboard behaviour;
4. edges: telemetry, logs, figures, configuration, the CLI (:mod:`pvtol_mav.cli`).
"""

__version__ = "0.1.0"
