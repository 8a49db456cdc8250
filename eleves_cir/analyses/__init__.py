"""Analyses built on runs of a net: figures of merit of a result (:mod:`.metrics`) and
design-space sweeps over parameters and models (:mod:`.sweep`)."""
