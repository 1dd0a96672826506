"""Remove by words (001): image-text encoders, the LERF crop pyramid, relevancy and per-point removal."""
