"""exoapp: muscle-specific force control of a pneumatically actuated leg exoskeleton.

Layers (a lower one never imports a higher one)::

    model -> optimize -> io / sim -> control -> session -> cli / tui
"""

__version__ = "0.1.0"
