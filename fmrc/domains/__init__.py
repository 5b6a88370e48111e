"""Problem domains of the challenge. Domains never import each other."""
