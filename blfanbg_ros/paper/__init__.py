"""The Section 5 rerun, its report and figures."""
