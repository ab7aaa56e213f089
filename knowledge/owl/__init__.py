"""The OWL backend: the task ontology (OWL 2 + SWRL) reasoned by Pellet, warm (JPype) or cold."""
