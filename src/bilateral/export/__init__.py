"""What a finished run can be turned into: files for the tools of the field."""
