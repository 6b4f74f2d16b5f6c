"""The corpus of broken, hostile and badly packaged submissions (issue 6)."""
