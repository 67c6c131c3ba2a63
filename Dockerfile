# One image for every site half; docker-compose.yml picks the command per service.
FROM python:3.11-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libgl1 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md LICENSE ./
COPY protocol protocol
COPY sender sender
COPY receiver receiver
COPY models models
COPY gazelink gazelink
RUN pip install --no-cache-dir .
ENTRYPOINT []
