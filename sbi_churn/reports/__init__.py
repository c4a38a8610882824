"""Reports: the Markdown and files written for a posterior fit and for the paper's reproduction."""
