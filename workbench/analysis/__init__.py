"""Pure frequency-domain analysis: exact astatism, residuals, bandwidths, gains."""
