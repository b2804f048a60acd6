# fwvr-server, headless. Multi-stage: build on Debian 12 with the same
# packages as scripts/install_deps.sh (without GL, Xvfb and Catch2), run as a
# non-root user with only the runtime libraries.
#
#   docker build -f docker/Dockerfile -t fwvr-server .
#   docker run --rm -p 7341:7341 fwvr-server                      # built-in phantom
#   docker run --rm -p 7341:7341 -v /data:/data:ro fwvr-server \
#       --volume ct=/data/CThead.nhdr --storage half
FROM debian:bookworm AS build
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      cmake ninja-build pkg-config g++ \
      libfftw3-dev zlib1g-dev libpng-dev libspdlog-dev libopenexr-dev libimath-dev libinsighttoolkit5-dev \
      libssl-dev libboost-dev protobuf-compiler libprotobuf-dev libcli11-dev nlohmann-json3-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DFWVR_BUILD_VIEWER=OFF -DFWVR_BUILD_TESTS=OFF -DFWVR_BUILD_BENCH=OFF \
    && cmake --build /build --target fwvr-server fwvr-client fwvr-render

FROM debian:bookworm-slim
RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libfftw3-single3 libprotobuf32 libopenexr-3-1-30 libimath-3-1-29 libinsighttoolkit5.2 zlib1g libpng16-16 libspdlog1.10 libfmt9 libssl3 ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /nonexistent --shell /usr/sbin/nologin fwvr
COPY --from=build /build/server/fwvr-server /build/render/fwvr-render /build/client/fwvr-client /usr/local/bin/
USER fwvr
# Port, token and TLS come from the environment, read by the server and by
# the health check alike (a --port, --token or --tls-* among the run
# arguments would be seen by the server only). A token needs TLS (or
# --allow-plaintext-token among the run arguments); FWVR_TLS_NAME is the
# name in the certificate, which the health check verifies on 127.0.0.1,
# FWVR_TLS_CA its CA file when the system store does not hold that CA:
#   docker run -e FWVR_PORT=7400 -e FWVR_TOKEN=s3cret -e FWVR_TLS_CERT=/tls/cert.pem \
#       -e FWVR_TLS_KEY=/tls/key.pem -e FWVR_TLS_NAME=fwvr.example.org -v /etc/fwvr/tls:/tls:ro \
#       -p 7400:7400 fwvr-server
ENV FWVR_PORT=7341 FWVR_TOKEN= FWVR_TLS_CERT= FWVR_TLS_KEY= FWVR_TLS_NAME= FWVR_TLS_CA=
EXPOSE 7341
# Healthy when the daemon answers a hello (with the token) and lists its datasets.
HEALTHCHECK --interval=30s --timeout=5s --start-period=120s --retries=3 \
  CMD ["sh", "-c", "exec fwvr-client --headless --list --port \"$FWVR_PORT\" ${FWVR_TOKEN:+--token \"$FWVR_TOKEN\"} ${FWVR_TLS_CERT:+--tls --tls-name \"${FWVR_TLS_NAME:-localhost}\" ${FWVR_TLS_CA:+--tls-ca \"$FWVR_TLS_CA\"}} --timeout-ms 3000"]
ENTRYPOINT ["sh", "-c", "exec fwvr-server --bind 0.0.0.0 --port \"$FWVR_PORT\" ${FWVR_TOKEN:+--token \"$FWVR_TOKEN\"} ${FWVR_TLS_CERT:+--tls-cert \"$FWVR_TLS_CERT\" --tls-key \"$FWVR_TLS_KEY\"} \"$@\"", "fwvr-server"]
