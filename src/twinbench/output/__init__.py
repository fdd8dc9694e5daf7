"""Results folders, figures and reports."""
