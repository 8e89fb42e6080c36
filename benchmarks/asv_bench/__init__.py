"""airspeed velocity (asv) suite of ctxfilter: ``asv continuous 40e04dc HEAD`` from the repository root."""
