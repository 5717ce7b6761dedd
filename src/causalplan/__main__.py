from causalplan.cli import app

app()
