# HitchView runtime image, built offline: the base image comes from Debian's packages
# (deploy/docker/build-images.sh), the Python packages from a wheelhouse made on the host.
# Nothing inside the build reaches a package registry, as on a vehicle without network.
# The vehicle's services only: the project without extras (pyproject.toml: `view` and `dev` stay out).
ARG BASE_IMAGE=hitchview-base:bookworm

# The wheelhouse is needed only to install from: a stage of its own, so that its layer (every wheel,
# a few hundred MB) never becomes part of the image; only the virtual environment is copied on.
FROM ${BASE_IMAGE} AS install
COPY build/wheelhouse /tmp/wheelhouse
RUN python3 -m venv /opt/hitchview \
    && /opt/hitchview/bin/pip install --no-index --no-cache-dir --find-links /tmp/wheelhouse hitchview

FROM ${BASE_IMAGE}
COPY --from=install /opt/hitchview /opt/hitchview
# The services' entry points, READMEs and settings (services/services.yaml lists them).
COPY services /opt/hitchview/services

ENV PATH=/opt/hitchview/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /opt/hitchview
ENTRYPOINT ["hitchview"]
CMD ["--help"]
