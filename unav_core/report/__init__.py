"""Reports: paper tables, figures and the check against the paper."""
