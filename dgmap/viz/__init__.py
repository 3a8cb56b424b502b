"""Pictures: matplotlib figures (``plots``) and Rerun recordings (``recording``)."""
