"""The paper's study: free falls and clustering, training, evaluation, metrics and the report."""
