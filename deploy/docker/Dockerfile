# HitchView runtime image, built offline: the base image comes from Debian's packages
# (deploy/docker/build-images.sh), the Python packages from a wheelhouse made on the host.
# Nothing inside the build reaches a package registry, as on a vehicle without network.
ARG BASE_IMAGE=hitchview-base:bookworm
FROM ${BASE_IMAGE}

COPY build/wheelhouse /tmp/wheelhouse
RUN python3 -m venv /opt/hitchview \
    && /opt/hitchview/bin/pip install --no-index --find-links /tmp/wheelhouse hitchview \
    && rm -rf /tmp/wheelhouse
# The services' entry points, READMEs and settings (services/services.yaml lists them).
COPY services /opt/hitchview/services

ENV PATH=/opt/hitchview/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /opt/hitchview
ENTRYPOINT ["hitchview"]
CMD ["--help"]
