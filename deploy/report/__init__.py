"""What a run says: the summary figures, the paper's figures (PNG), and the comparison of two runs."""
