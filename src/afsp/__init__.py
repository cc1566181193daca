"""Agentic Fast-Slow Planning (AFSP).

A hierarchical driving stack: a topology detector turns frames into an ego-centric graph, a decision maker turns
the graph into directives, the Semantic-Guided A* turns directives into a path, and an LTV-MPC tracks it at 10 Hz.
``docs/design.md`` describes the data flow, the conventions and the contracts (cited as "DESIGN §N").
"""

__version__ = "0.1.0"
