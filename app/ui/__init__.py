"""The web dashboard served under ``/ui/``: server-rendered pages and a server-side FRAM drawing."""
