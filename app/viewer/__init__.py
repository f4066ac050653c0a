"""The viser 3D viewer: scene (:mod:`.scene`), GUI panel (:mod:`.gui`), and the glue (:mod:`.viewer`)."""
