"""pam_identify package."""
