# Multi-stage build of every mtmarl program on Debian 12 (CPU LibTorch).
#   docker build -f deploy/container/Dockerfile -t mtmarl:0.1.0 .
# A CUDA variant: see docs/deploy.md ("CUDA image").
FROM debian:12 AS build
WORKDIR /src
COPY deploy/install-deps.sh deploy/install-deps.sh
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends ca-certificates \
    && deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DMTMARL_BUILD_TESTS=OFF \
      -DMTMARL_BUILD_BENCHMARKS=OFF \
    && cmake --build /build -j "$(nproc)"

FROM debian:12 AS runtime
# Runtime libraries only (the -dev packages pull these in at build time).
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libtorch1.13 libopenblas0-openmp libsqlite3-0 \
      libyaml-cpp0.7 libfmt9 libzstd1 libssl3 libprometheus-cpp-core1.0 \
      libprometheus-cpp-pull1.0 libgif7 libpng16-16 gnuplot-nox ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --home /var/lib/mtmarl mtmarl
COPY --from=build /build/bin/ /usr/local/bin/
USER mtmarl
EXPOSE 7070 9464
ENTRYPOINT ["/usr/local/bin/mtcoord"]
