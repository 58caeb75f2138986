# slipmap: multi-stage build. Stage 1 compiles the release binaries in the official Rust image;
# stage 2 is a slim Debian runtime with the node executable, the CLI (for `slipmap play`), the
# default parameter file and the demo bag.
# Build from the repository root:  docker build -f docker/Dockerfile -t slipmap .
FROM rust:1.88-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p slipmap -p slipmap-node --bins \
 && strip target/release/slipmap target/release/slipmap_node

FROM debian:bookworm-slim AS runtime
RUN useradd --create-home --uid 1000 slipmap
COPY --from=build /src/target/release/slipmap_node /usr/local/bin/slipmap_node
COPY --from=build /src/target/release/slipmap /usr/local/bin/slipmap
COPY config/ /opt/slipmap/config/
COPY bags/ /opt/slipmap/bags/
USER slipmap
WORKDIR /home/slipmap
# Samples and model snapshots (DESIGN.md section 5) live in a volume so that they survive restarts.
VOLUME ["/home/slipmap/data"]
ENV ROS_DOMAIN_ID=0 RUST_LOG=info,rustdds=error
ENTRYPOINT ["slipmap_node"]
CMD ["--ros-args", "--params-file", "/opt/slipmap/config/slipmap.yaml", "-p", "data_dir:=/home/slipmap/data"]
