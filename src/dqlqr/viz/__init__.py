"""Views of a trace: meshcat playback (live or one offline HTML file) and matplotlib figures."""
