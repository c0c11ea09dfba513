# A slim image that installs rackqc exactly as the README does and serves the dashboard.
# The same image runs the nightly job and the Dask scheduler and workers (deploy/compose.yaml).
FROM python:3.11-slim

WORKDIR /opt/rackqc
COPY . .
RUN python3 -m venv .venv && .venv/bin/pip install --no-cache-dir -e .

# Not root: the dashboard faces a network. /data is created here so that a new named volume
# mounted on it belongs to this user; an inbox or users file bind-mounted from the host must
# be readable (the inbox writable: ingest moves files to the archive) by uid 10001.
RUN useradd --system --uid 10001 --home-dir /opt/rackqc rackqc && mkdir /data && chown rackqc /data
USER rackqc
ENV PATH="/opt/rackqc/.venv/bin:${PATH}" \
    RACKQC_DATA=/data
VOLUME ["/data"]
EXPOSE 8050
# 0.0.0.0 needs authentication or rackqc refuses to start: basic auth with the users file
# mounted as a secret (deploy/compose.yaml; add users with python -m rackqc.dashboard.auth FILE NAME).
CMD ["rackqc", "serve", "--host", "0.0.0.0", "--port", "8050", "--auth-file", "/run/secrets/rackqc-users"]
