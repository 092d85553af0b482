"""The writing: a report's sections and files, its figures and their plan, Markdown, the
README's headline and the reports' index, the walker and Hardcore reports' text, and the
regeneration of a committed report. It reads :mod:`analysis.numbers`, which never reads it."""
