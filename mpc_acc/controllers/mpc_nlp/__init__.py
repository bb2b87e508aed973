"""mpc_nlp."""
