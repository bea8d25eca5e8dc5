"""The report of a posterior (HTML, Markdown, figures) and the LM fit as text."""
