# avmfss as a service: `docker build -t avmfss .` then
# `docker run -p 8080:8080 -v avmfss-data:/data avmfss`.
# Two stages: a full Rust toolchain builds the binary (SQLite is compiled in
# by sqlx), a slim Debian runs it.

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# Dependencies first, so that a change to the sources reuses their layer:
# the three crates' manifests with empty sources.
COPY Cargo.toml Cargo.lock build.rs ./
COPY crates/sim/Cargo.toml crates/sim/
COPY crates/core/Cargo.toml crates/core/
RUN mkdir -p src migrations crates/sim/src crates/core/src \
    && echo 'fn main() {}' > src/main.rs \
    && touch src/lib.rs crates/sim/src/lib.rs crates/core/src/lib.rs \
    && cargo build --release --locked --bin avmfss || true
COPY crates crates
COPY src src
COPY migrations migrations
RUN touch src/main.rs src/lib.rs crates/sim/src/lib.rs crates/core/src/lib.rs \
    && cargo build --release --locked --bin avmfss

FROM debian:bookworm-slim
RUN useradd --system --create-home --home-dir /data --shell /usr/sbin/nologin avmfss
COPY --from=build /src/target/release/avmfss /usr/local/bin/avmfss
COPY campaigns /opt/avmfss/campaigns
USER avmfss
WORKDIR /data
# The SQLite database (and its WAL) live on this volume.
VOLUME ["/data"]
EXPOSE 8080
ENTRYPOINT ["avmfss", "serve", "--addr", "0.0.0.0:8080", "--db", "/data/avmfss.db"]
