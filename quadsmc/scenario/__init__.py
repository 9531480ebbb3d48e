"""Parameters and scenarios: every named parameter with its default, unit and rule (:mod:`.params`), mode labels in frames and files (:mod:`.modes`), and parameter files (:mod:`.paramfile`)."""
