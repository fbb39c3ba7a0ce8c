"""pam_control package."""
