"""Many captures at once: ``nerftwin batch`` runs ``nerftwin run`` per capture as Ray tasks."""
