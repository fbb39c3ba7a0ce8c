"""pam_sim package."""
