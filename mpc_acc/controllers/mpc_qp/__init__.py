"""mpc_qp."""
