"""Command-line tools: tvsl_design, itae_report, tvsl_demo."""
