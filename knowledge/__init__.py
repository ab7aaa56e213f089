"""Task knowledge: observation/decision types, the task model (OWL+SWRL, ASP) and its reasoners."""
