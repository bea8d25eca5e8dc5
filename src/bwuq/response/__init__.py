"""What a model does with an input: steady states and transients, predictions along a record,
the engineering quantities of its loops."""
