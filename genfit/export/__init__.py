"""Export a fit result: STEP, glTF, IFC, JSON-LD, deviation, HTML report (see export_result)."""
