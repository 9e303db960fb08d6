-- Databases of the PRLP stack (run once by the postgres image on an empty data volume).
CREATE DATABASE mlflow OWNER prlp;
CREATE DATABASE mlflow_auth OWNER prlp;
CREATE DATABASE prefect OWNER prlp;
